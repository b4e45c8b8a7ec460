#!/usr/bin/env bash
# Round 9 of GR-ConvNet (docs/studies/grconvnet_training.md, "Round 9" and its amendment), every
# step in the pre-declared order, each going on from where an earlier call stopped:
#   0. the four training folders, while the training is not finished (data/ is local: a fresh
#      machine starts them again; each command is deterministic in its seed, so a rerun makes the
#      same scenes);
#   1. the training (float32, resumed from runs/grc9/round9.pt.resume while one is there);
#   2. the test set test4, made only once round 9 is trained;
#   3. round 5 (the shipped weights) and round 9 on test4, once each, both metrics;
#   4. the full Niryo protocol with round 9 (seed 0, 315 trials) into runs/niryo_round9.
# Then `python benchmarks/grconvnet_round9_judge.py` applies the declared rule to what it wrote.
# Run from the repository root: bash benchmarks/grconvnet_round9.sh. Ctrl-C or SIGTERM stops the
# step in flight, keeping what it finished; the next call goes on. Outputs: runs/grc9/*.log, each
# command's printout, whose last line is its --json summary.
set -euo pipefail
DG=${DG:-.venv/bin/drake-grasp}

# run CMD...: one step, stopped with the script (steps.sh)
source "$(dirname "$0")/steps.sh"
mkdir -p runs/grc9
W9=runs/grc9/round9.pt

# the data only while the training is not finished (its weights' JSON, kept on main, has the held-out
# figures once it is); a folder is complete when every scene has its camera.json (written last, so it
# marks a whole sample)
trained() { [ ! -e "$W9.resume" ] && grep -q '"image_wise_accuracy"' "${W9%.pt}.json" 2>/dev/null; }
if ! trained; then
    for spec in grconvnet_h:3500:0 grconvnet_h_s3:2000:3 grconvnet_h_s4:1500:4 grconvnet_h_fresh:300:1; do
        IFS=: read -r name scenes seed <<< "$spec"
        if [ "$(find "data/$name" -name 'pcd*camera.json' 2>/dev/null | wc -l)" -lt "$scenes" ]; then
            run "$DG" dataset grconvnet --out "data/$name" --scenes "$scenes" --seed "$seed" --holds results/holds \
                --workers 2 --json >> runs/grc9/data.log
        fi
    done
    echo "round 9's data complete"
fi

train=("$DG" train grconvnet --data data/grconvnet_h --extra-data data/grconvnet_h_s3
       --extra-data data/grconvnet_h_s4 --extra-data data/grconvnet_h_fresh
       --init models/grconvnet_c16_rgbd.pt --out "$W9" --epochs 5 --lr 5e-4 --fp32 --json)
if [ -e "$W9.resume" ]; then
    run "${train[@]}" --resume >> runs/grc9/train.log
elif ! trained; then
    run "${train[@]}" >> runs/grc9/train.log
fi
echo "round 9 trained: $W9"

# test4 is needed only while an evaluation on it is missing (a later session that has both logs,
# kept on main, goes straight to the protocol)
if [ ! -s runs/grc9/eval_round5_test4.log ] || [ ! -s runs/grc9/eval_round9_test4.log ]; then
    if [ "$(find data/grconvnet_test4 -name 'pcd*camera.json' 2>/dev/null | wc -l)" -lt 3000 ]; then
        run "$DG" dataset grconvnet --out data/grconvnet_test4 --scenes 3000 --seed 13 --holds results/holds --workers 2
    fi
    echo "test4 complete"
fi

for r in 5 9; do
    w=models/grconvnet_c16_rgbd.pt; [ $r = 9 ] && w=$W9
    out=runs/grc9/eval_round${r}_test4.log
    if [ ! -s "$out" ]; then
        run "$DG" eval grconvnet --data data/grconvnet_test4 --all --metric both --weights "$w" --json > "$out.tmp"
        mv "$out.tmp" "$out"
    fi
    echo "round $r on test4: $out"
done

if [ -e runs/niryo_round9/results.sqlite ]; then resume=--resume; else resume=; fi
run "$DG" experiment niryo --workers 2 --weights "$W9" --out runs/niryo_round9 $resume --json >> runs/grc9/niryo_round9.log
echo "the Niryo protocol with round 9: runs/niryo_round9"
