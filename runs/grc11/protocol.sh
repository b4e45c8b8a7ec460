#!/bin/bash
cd /work/main
D=.venv/bin/drake-grasp; export DRAKE_GRASP_OBJECTS=/tmp/objects
$D experiment niryo --workers 2 --weights runs/grc11/round11.pt --out runs/niryo_round11 --json > runs/grc11/niryo_round11.log 2>&1
echo "catalogue done $(date)" >> runs/grc11/script.log
$D experiment niryo --objects mug bottle notebook torus --workers 2 --weights runs/grc11/round11.pt --out runs/objects_round11 --json > runs/grc11/objects_round11.log 2>&1
echo "objects done $(date)" >> runs/grc11/script.log
