#!/usr/bin/env bash
# Robustness regression gate for a model team's CI (plain shell).
#
#   MODEL=tt_deit CHECKPOINT=checkpoints/model.ckpt DATA=kitti:/data/kitti \
#     SPLIT_FILE=splits/eigen/test_files.txt examples/ci/robustness-gate.sh baselines/robustness.json
#
# First time (or after a deliberate change): add --update as the second argument
# to write / rewrite the baseline from this run's cards, and commit it.
# Exit codes (from rbsfm check): 0 ok, 1 regression / missing card / changed
# checkpoint, 2 input error, 3 baseline stale (protocol or suite version changed).
set -euo pipefail
baseline=${1:?usage: robustness-gate.sh BASELINE.json [--update]}
model=${MODEL:?set MODEL}
results=${RESULTS:-results-ci}
args=(--model "$model" --results "$results" --limit "${LIMIT:-50}" --quiet)
[ -n "${CHECKPOINT:-}" ] && args+=(--checkpoint "$CHECKPOINT")
[ -n "${DATA:-}" ] && args+=(--data "$DATA")
[ -n "${SPLIT_FILE:-}" ] && args+=(--split-file "$SPLIT_FILE")
rbsfm run "${args[@]}" --suite corruptions
rbsfm run "${args[@]}" --suite pgd --eps 1,4
if [ "${2:-}" = "--update" ]; then
  if [ -f "$baseline" ]; then
    rbsfm check --baseline "$baseline" --results "$results" --update
  else
    rbsfm check --results "$results" --save-baseline "$baseline"
  fi
else
  # retrained checkpoints are judged against the old numbers of the same model
  rbsfm check --baseline "$baseline" --results "$results" --match model --format md | tee robustness-verdict.md
fi
