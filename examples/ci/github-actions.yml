# .github/workflows/robustness.yml: fail a pull request that makes the model less robust.
# Copy into your repository; commit the baseline written by
#   MODEL=... CHECKPOINT=... examples/ci/robustness-gate.sh baselines/robustness.json --update
name: robustness
on: [pull_request]
jobs:
  gate:
    runs-on: ubuntu-latest   # or a self-hosted GPU runner (add --device cuda in the script)
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: install
        run: |
          pip install torch==2.13.0          # first, so pip keeps this build
          pip install robustbench-sfm
          pip install --no-deps imagecorruptions==1.1.2
      - name: robustness gate
        env:
          MODEL: tt_deit
          CHECKPOINT: checkpoints/model.ckpt
          DATA: kitti:${{ github.workspace }}/data/kitti
          SPLIT_FILE: splits/eigen/test_files.txt
        run: bash examples/ci/robustness-gate.sh baselines/robustness.json
      - name: verdict
        if: always()
        run: cat robustness-verdict.md >> "$GITHUB_STEP_SUMMARY"
