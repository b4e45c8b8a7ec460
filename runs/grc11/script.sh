#!/bin/bash
set -e
cd /work/main
D=.venv/bin/drake-grasp
$D dataset grconvnet --out data/grconvnet_test7 --scenes 3000 --seed 55 --holds results/holds --workers 2 > runs/test7/data.log 2>&1
echo "test7 done $(date)" >> runs/grc11/script.log
$D train grconvnet --data data/grconvnet_h --init models/grconvnet_c16_rgbd.pt --out runs/grc11/round11.pt --epochs 3 --lr 2e-4 --quality-target angle_correct --json > runs/grc11/train.log 2>&1
echo "train done $(date)" >> runs/grc11/script.log
$D eval grconvnet --data data/grconvnet_test7 --all --metric both --weights models/grconvnet_c16_rgbd.pt --json --threads 1 > runs/test7/eval_round9.log 2>&1 &
$D eval grconvnet --data data/grconvnet_test7 --all --metric both --weights runs/grc11/round11.pt --json --threads 1 > runs/test7/eval_round11.log 2>&1 &
wait
echo "evals done $(date)" >> runs/grc11/script.log
