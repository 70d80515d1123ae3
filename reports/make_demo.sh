#!/usr/bin/env bash
# Regenerates the committed demo leaderboard (reports/demo/) from the shipped
# demo weights on the embedded default: clean + the 15 corruptions on 200
# synthetic test images (enough for intervals that resolve most differences)
# and the depth-aware corruptions-3d on the same images,
# the attacks (pgd, pgd-gt at every eps) on the first 8 of them; the
# leaderboard's attack columns (pgd and pgd-gt at eps 4 and 16, flip, the
# worst case at eps 4 and 16 with the fast budget) and APGD at their gradient
# counts (apgd-equal, eps 4 and 16) on the first 32; the efficiency card, and pose
# robustness on the first 300 frames of the synthetic odometry split (one
# 100-800 m devkit segment), the four models with known answers (clean + the 15
# corruptions on the 200 images; the worst case at eps 4 on 32 images for the
# adversarially trained one), the nine models' corruption cards again label-free
# (against their own clean prediction: 10 min), the learned perturbations (uap, patch, patch-3d) at the fast
# budget on 32 images with monodepth2's patches transferred (30 min), then `rbsfm report`. About 150 min on 2 cores.
# Cards land in reports/demo/results (committed; their previews are not).
#   bash reports/make_demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${VIRTUAL_ENV:-}" ] || . .venv/bin/activate
results=reports/demo/results
for model in ${MODELS:-monodepth2 tc ct tt_deit tt_pvt}; do
  rbsfm run --model "$model" --suite corruptions --limit 200 --results "$results" --quiet
  rbsfm run --model "$model" --suite corruptions-3d --limit 200 --results "$results" --quiet
  rbsfm run --model "$model" --suite efficiency --results "$results" --quiet
  for suite in pgd pgd-gt; do
    rbsfm run --model "$model" --suite "$suite" --limit 8 --results "$results" --quiet
  done
  # the leaderboard's attack columns, and the equal-gradient references of the worst-case gaps, on 32 images
  for suite in pgd pgd-gt apgd-equal; do
    rbsfm run --model "$model" --suite "$suite" --eps 4,16 --limit 32 --results "$results" --quiet
  done
  rbsfm run --model "$model" --suite flip --limit 32 --results "$results" --quiet
  # the leaderboard's adversarial columns: the worst case per image (fast budget: a lower bound)
  rbsfm run --model "$model" --suite worst-case --budget fast --eps 4,16 --limit 32 --results "$results" --quiet
done
# the models with known answers (the validity table: each against monodepth2, paired): what it compares
for model in ${KNOWN_MODELS:-monodepth2_prefilter monodepth2_noise_aug monodepth2_blur_aug monodepth2_adv4}; do
  rbsfm run --model "$model" --suite corruptions --limit 200 --results "$results" --quiet
done
# label-free (--reference clean-prediction): the same corruption cards of all nine against each model's own clean
# prediction; where both exist the report says how alike the two rank the models (docs/PROTOCOLS.md §13.3)
for model in ${MODELS:-monodepth2 tc ct tt_deit tt_pvt} ${KNOWN_MODELS:-monodepth2_prefilter monodepth2_noise_aug \
             monodepth2_blur_aug monodepth2_adv4}; do
  rbsfm run --model "$model" --suite corruptions --limit 200 --reference clean-prediction --results "$results" --quiet
done
# adversarial training's effect, on the same 32 images as its twin's (monodepth2's, above)
rbsfm run --model monodepth2_adv4 --suite worst-case --budget fast --eps 4 --limit 32 --results "$results" --quiet
# the learned perturbations at the fast budget (the card names say so: uap_fast, patch_far_fast, ...), learned on
# the val split, measured on the first 32 test images: one universal delta per objective at eps 4, the image-space
# patches, the textures printed in the scene; then monodepth2's patches and textures on the other four (transfer)
for model in ${MODELS:-monodepth2 tc ct tt_deit tt_pvt}; do
  rbsfm run --model "$model" --suite uap --budget fast --eps 4 --limit 32 --results "$results" --quiet
  rbsfm run --model "$model" --suite patch --budget fast --limit 32 --results "$results" --quiet
  rbsfm run --model "$model" --suite patch-3d --budget fast --limit 32 --results "$results" --quiet
done
for model in ${TRANSFER_MODELS:-tc ct tt_deit tt_pvt}; do
  for suite in patch patch-3d; do
    rbsfm run --model "$model" --suite "$suite" --budget fast --limit 32 --transfer-from monodepth2 \
      --results "$results" --quiet
  done
done
for model in ${POSE_MODELS:-monodepth2 tt_deit}; do
  rbsfm run --model "$model" --split odom --suite corruptions --limit 300 --results "$results" --quiet
done
rbsfm report --results "$results" --out reports/demo
