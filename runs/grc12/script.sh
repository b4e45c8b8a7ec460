#!/bin/bash
cd /work/main
while kill -0 10304 2>/dev/null; do sleep 10; done
echo "test8 done $(date)" >> runs/grc12/script.log
kill -CONT 10660
while kill -0 10660 2>/dev/null; do sleep 10; done
echo "train done $(date)" >> runs/grc12/script.log
D=.venv/bin/drake-grasp
export PYTHONPATH=/work/wt12
$D eval grconvnet --data data/grconvnet_test8 --all --metric both --weights models/grconvnet_c16_rgbd.pt --json --threads 1 > runs/test8/eval_round9.log 2>&1 &
$D eval grconvnet --data data/grconvnet_test8 --all --metric both --weights runs/grc12/round12.pt --json --threads 1 > runs/test8/eval_round12.log 2>&1 &
wait
echo "evals done $(date)" >> runs/grc12/script.log
