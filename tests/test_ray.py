"""The Ray executor on one machine: a local Ray instance (2 CPUs) writes the
cards the local executor writes, and a worker killed mid-sweep costs a retry,
not a card."""
import os
import signal
import threading
import time
from pathlib import Path

import pytest
import torch
from test_executors import SMALL, card_values, run_small

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.harness.runner import benchmark

ray = pytest.importorskip("ray", reason="the [ray] extra is not installed (CI installs it)")
TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def kill_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill")
    (d / "released").write_text("")  # the killable model only blocks while this file is absent
    return d


@pytest.fixture(scope="module", autouse=True)
def ray_instance(kill_dir, tmp_path_factory):
    """One local instance for the module. Workers get the test cache, the test
    helpers on their path, and the kill switch of the killable model."""
    cache = os.environ.get("RBSFM_CACHE_FOR_TESTS") or str(tmp_path_factory.getbasetemp() / "rbsfm-cache")
    env = {"RBSFM_CACHE": cache, "RBSFM_KILL_TEST_DIR": str(kill_dir),  # the cache conftest gives every test
           "PYTHONPATH": os.pathsep.join([str(TESTS), str(TESTS.parent)])}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ck")
    torch.manual_seed(0)
    return {name: str(rb.create_model(name).save(folder / f"{name}.safetensors")) for name in ("monodepth2", "tt_deit")}


def test_ray_writes_the_cards_the_local_executor_writes(checkpoints, tmp_path):
    local = run_small(checkpoints, tmp_path / "local")
    on_ray = run_small(checkpoints, tmp_path / "ray", executor="ray")
    assert len(local) == 8 and on_ray == local
    # a second Ray run finds every card and submits nothing
    before = {p: p.stat().st_mtime_ns for p in R.iter_card_files(tmp_path / "ray")}
    run_small(checkpoints, tmp_path / "ray", executor="ray")
    assert {p: p.stat().st_mtime_ns for p in R.iter_card_files(tmp_path / "ray")} == before


def test_a_killed_worker_is_retried_and_no_card_is_lost_or_doubled(kill_dir, tmp_path):
    model = "killable_model:factory"
    (kill_dir / "released").unlink()
    killed = []

    def killer():  # the first worker that starts a depth call is killed, then the rest may go on
        deadline = time.time() + 120
        while time.time() < deadline:
            pids = sorted(kill_dir.glob("pid.*"))
            if pids:
                pid = int(pids[0].read_text())
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                break
            time.sleep(0.05)
        (kill_dir / "released").write_text("")

    thread = threading.Thread(target=killer)
    thread.start()
    try:
        df = benchmark(model, SMALL, limit=3, batch_size=2, results=str(tmp_path / "ray"), progress=False,
                       executor="ray", max_retries=2)
    finally:
        thread.join()
    assert len(killed) == 1
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)  # that worker is really gone
    assert len(df) == len(SMALL.perturbations)
    files = list(R.iter_card_files(tmp_path / "ray"))
    assert len(files) == len(SMALL.perturbations)  # one card per job: none lost, none doubled
    assert not [p for p in (tmp_path / "ray").rglob("*.tmp")]
    # and the cards are the ones an undisturbed local run writes
    benchmark(model, SMALL, limit=3, batch_size=2, results=str(tmp_path / "local"), progress=False)
    assert card_values(tmp_path / "ray") == card_values(tmp_path / "local")
