"""Re-ship demo weights: train (or reuse this machine's cached training of)
each named model, copy the checkpoint into the package, and print the
`SHIPPED` rows to paste into robustbench_sfm/training/demo_zoo.py. Commit
the files, the rows and the re-measured gate baseline (`.ci/gate --update`)
together, and regenerate the demo leaderboard (`bash reports/make_demo.sh`).

    python tools/ship_demo_weights.py monodepth2 tc ct tt_deit tt_pvt
"""
from __future__ import annotations

import shutil
import sys

from robustbench_sfm.files import file_sha256
from robustbench_sfm.training.demo_zoo import SHIPPED_DIR, demo_key, trained_demo_checkpoint

DEFAULT = ["monodepth2", "tc", "ct", "tt_deit", "tt_pvt",
           "monodepth2_noise_aug", "monodepth2_blur_aug", "monodepth2_adv4"]  # the known answers, trained


def main(names: list[str]) -> None:
    SHIPPED_DIR.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in names:
        trained = trained_demo_checkpoint(name)
        out = SHIPPED_DIR / f"{name}.safetensors"
        shutil.copyfile(trained, out)
        rows.append(f'    "{name}": ShippedWeights("{demo_key(name)}", "{file_sha256(out)}"),')
        print(f"{name}: {out} ({out.stat().st_size / 2**20:.1f} MiB) from {trained}", file=sys.stderr)
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)
