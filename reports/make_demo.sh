#!/usr/bin/env bash
# Regenerates the committed demo leaderboard (reports/demo/): the bundled demo
# models on the embedded default, every suite on 2 test images, and pose
# robustness on the first 300 frames of the synthetic odometry split (one
# 100-800 m devkit segment), then `rbsfm report`. Cards land in
# reports/demo/results (committed; their previews are not).
#   bash reports/make_demo.sh            (demo checkpoints train first if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${VIRTUAL_ENV:-}" ] || . .venv/bin/activate
results=reports/demo/results
for model in ${MODELS:-monodepth2 tc ct tt_deit tt_pvt}; do
  rbsfm run --model "$model" --suite all --limit 2 --results "$results" --quiet
done
for model in ${POSE_MODELS:-monodepth2 tt_deit}; do
  rbsfm run --model "$model" --split odom --suite corruptions --limit 300 --results "$results" --quiet
done
rbsfm report --results "$results" --out reports/demo
