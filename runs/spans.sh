#!/bin/bash
# Issue 14 item 1, fourth round (2026-12-17): A3's settings (ppo_best) with the `spans` action
# mode (44 actions: one per muscle group and span, both sides together) instead of `groups`
# (20), which cannot hold the targets at rest (docs/training.md, "Spans").
# Usage: [W_R=0.1] runs/spans.sh NAME STEPS [extra ppo flags]
set -e
cd /work/main
export ARTISYNTH_SERVER_BIN=$PWD/target/release/artisynth-server
name=$1; steps=$2; shift 2
mkdir -p runs/spans
exec .venv/bin/artisynth-rl train --env LumbarSpine-v1 --total-timesteps $steps --num-envs 64 \
  --learning-rate 3e-4 --seed 1 --checkpoint-every 250 --eval-episodes 20 --eval-max-steps 100 \
  --observation full --action spans --max-steps 100 --ent-coef 0 --no-progress \
  --schedule-log-std --log-std-init -1 --log-std-final -3 \
  --env-config "{\"terminate_on_success\": false, \"tracking_penalty\": \"linear\", \"weights\": {\"w_r\": ${W_R:-0.1}}}" \
  --run-dir runs/spans/$name "$@" > runs/spans/$name.log 2>&1
