#!/usr/bin/env bash
# DAgger round 4 of the cost network (docs/studies/dagger.md, "Round 4"), every step in the
# pre-declared order, each going on from where an earlier call stopped:
#   0. the offline folder data/visuomotor and the on-policy folder data/visuomotor_onpolicy4, while
#      the training is not finished (data/ is local: a fresh machine makes them again; both are
#      deterministic in their seeds);
#   1. the training (resumed from runs/vm4/costtogo_m2h3.pt.resume while one is there);
#   2. m2h2 and m2h3 on the on-policy folder's held-out approaches, once each (decide nothing);
#   3. the six CTR rows with the pair costtogo_holds.pt + m2h3 into runs/visuomotor_m2h3, failing
#      rows first, with the futility stop after the third.
# Then `python benchmarks/visuomotor_round4_judge.py` applies the declared rule to what it wrote.
# Run from the repository root: bash benchmarks/visuomotor_round4.sh. Ctrl-C or SIGTERM stops the
# step in flight, keeping what it finished; the next call goes on. Outputs: runs/vm4/*.log.
set -euo pipefail
DG=${DG:-.venv/bin/drake-grasp}
PY=${PY:-.venv/bin/python}

# run CMD...: one step, stopped with the script (steps.sh)
source "$(dirname "$0")/steps.sh"
mkdir -p runs/vm4
W=runs/vm4/costtogo_m2h3.pt
PAIR=(models/costtogo_holds.pt "$W")

# the weights' JSON has the held-out figures once the training has finished
trained() { [ ! -e "$W.resume" ] && grep -q '"image_wise"' "${W%.pt}.json" 2>/dev/null; }
evaluated() { [ -s runs/vm4/eval_m2h2_onpolicy4.log ] && [ -s runs/vm4/eval_m2h3_onpolicy4.log ]; }
if ! trained || ! evaluated; then
    # both commands resume, and return at once on a complete folder
    run "$DG" dataset visuomotor --out data/visuomotor --images 102400 --seed 0 --workers 2 --json >> runs/vm4/data_offline.log
    run "$DG" dataset visuomotor --on-policy --weights models/costtogo_holds.pt models/costtogo_m2h2.pt \
        --trials 600 --seed 4 --workers 2 --out data/visuomotor_onpolicy4 --json >> runs/vm4/data_onpolicy4.log
    echo "round 4's data complete"
fi

train=("$DG" train visuomotor --data data/visuomotor --extra-data data/visuomotor_onpolicy4
       --init models/costtogo_m2h2.pt --epochs 6 --lr 1e-4 --out "$W" --json)
if [ -e "$W.resume" ]; then
    run "${train[@]}" --resume >> runs/vm4/train.log
elif ! trained; then
    run "${train[@]}" >> runs/vm4/train.log
fi
echo "round 4 trained: $W"

for name in m2h2 m2h3; do
    w=models/costtogo_m2h2.pt; [ $name = m2h3 ] && w=$W
    out=runs/vm4/eval_${name}_onpolicy4.log
    if [ ! -s "$out" ]; then
        run "$DG" eval visuomotor --data data/visuomotor_onpolicy4 --weights "$w" --json > "$out.tmp"
        mv "$out.tmp" "$out"
    fi
done

# the store is kept on main as a snapshot after each row (runs/vm4/rows.sqlite, sqlite's backup:
# whole transactions only); a fresh machine starts from it
STORE=runs/visuomotor_m2h3/results.sqlite
snapshot() { "$PY" -c "import sqlite3, sys; s = sqlite3.connect(sys.argv[1]); d = sqlite3.connect(sys.argv[2]); s.backup(d); d.close()" "$STORE" runs/vm4/rows.sqlite.tmp && mv runs/vm4/rows.sqlite.tmp runs/vm4/rows.sqlite; }
if [ ! -e "$STORE" ] && [ -e runs/vm4/rows.sqlite ]; then
    mkdir -p runs/visuomotor_m2h3 && cp runs/vm4/rows.sqlite "$STORE"
fi
i=0
for row in clutter:on clutter:off clutter-moving:on clutter-moving:off single:on single:off; do
    IFS=: read -r scenario noise <<< "$row"
    run "$PY" -m drake_grasp.visuomotor.protocol --trials 400 --methods ctr --scenarios "$scenario" --noise "$noise" \
        --weights "${PAIR[@]}" --workers 2 --out runs/visuomotor_m2h3 >> runs/vm4/rows.log
    snapshot
    echo "row done: $scenario, noise $noise (snapshot runs/vm4/rows.sqlite)"
    i=$((i + 1))
    if [ $i = 3 ]; then  # the judge exits 3 where the futility stop applies, 2 on an error
        rc=0; "$PY" benchmarks/visuomotor_round4_judge.py --futility || rc=$?
        if [ $rc = 3 ]; then
            echo "futility stop: the round has failed (docs/studies/dagger.md, Round 4)"
            exit 0
        fi
        [ $rc = 0 ] || exit "$rc"
    fi
done
"$PY" benchmarks/visuomotor_round4_judge.py --json runs/vm4/judgement.json
