#!/bin/bash
# round 12's (b) and (c), run from a worktree of main so that edits to main do not reach the workers
cd /work/main
export PYTHONPATH=/work/wtp
D=.venv/bin/drake-grasp
$D experiment niryo --workers 2 --weights runs/grc12/round12.pt --out runs/niryo_round12 > runs/grc12/niryo_round12.log 2>&1
echo "catalogue done $(date)" >> runs/grc12/script.log
DRAKE_GRASP_OBJECTS=/tmp/objects $D experiment niryo --objects mug bottle notebook torus --workers 2 --weights runs/grc12/round12.pt --out runs/objects_round12 > runs/grc12/objects_round12.log 2>&1
echo "objects done $(date)" >> runs/grc12/script.log
