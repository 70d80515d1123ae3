import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def rbsfm_env(tmp_path):
    """Environment for subprocess runs of the CLI with an isolated cache."""
    env = dict(os.environ)
    env["RBSFM_CACHE"] = str(tmp_path / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    # never touch the user's real cache from tests unless a test opts in
    if "RBSFM_CACHE_FOR_TESTS" in os.environ:
        monkeypatch.setenv("RBSFM_CACHE", os.environ["RBSFM_CACHE_FOR_TESTS"])
    else:
        monkeypatch.setenv("RBSFM_CACHE", str(tmp_path_factory.getbasetemp() / "rbsfm-cache"))


def run_cli(args, env=None, cwd=None, timeout=600):
    import subprocess

    return subprocess.run(
        [sys.executable, "-m", "robustbench_sfm", *args],
        capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout,
    )
