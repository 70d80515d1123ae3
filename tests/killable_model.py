"""A plugin model for the executor tests (imported by name in Ray workers):
depth is a fixed function of the image, so every process computes the same
numbers. With $RBSFM_KILL_TEST_DIR set and no `released` file in it, the
first depth call writes this process's pid to `pid` and waits to be killed."""
import os
import time
from pathlib import Path

import torch

import robustbench_sfm as rb


class Killable(rb.ModelAdapter):
    name = "killable"
    input_size = (96, 320)

    def depth(self, images):
        folder = os.environ.get("RBSFM_KILL_TEST_DIR")
        if folder and not (Path(folder) / "released").exists():
            (Path(folder) / f"pid.{os.getpid()}").write_text(str(os.getpid()))
            deadline = time.time() + 120
            while not (Path(folder) / "released").exists() and time.time() < deadline:
                time.sleep(0.05)  # the test kills this process here
        gray = images.mean(dim=1, keepdim=True)
        return 2.0 + 40.0 * torch.sigmoid(4.0 * (gray - 0.5))


def factory(checkpoint=None, **kwargs):
    return Killable()
