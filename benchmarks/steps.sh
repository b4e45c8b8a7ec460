# Sourced by the multi-step round scripts (grconvnet_round9.sh, visuomotor_round4.sh): `run CMD...`
# runs one step as a child that SIGTERM/SIGINT to the script is passed on to (as SIGTERM), so
# `kill -TERM <script pid>` stops the step in flight the way it stops the command alone (bash
# would otherwise wait for the child, and a nohup'd job ignores SIGINT). Returns the step's status.
child=
trap '[ -n "$child" ] && kill -TERM "$child" 2>/dev/null' TERM INT
run() {
    "$@" &
    child=$!
    local rc
    while :; do
        wait "$child" && rc=0 || rc=$?
        kill -0 "$child" 2>/dev/null || break  # still running: the wait was cut by the trap
    done
    child=
    return "$rc"
}
