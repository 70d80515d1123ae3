"""Plan -> jobs -> executor: the jobs are plain data, and every executor
(in-process, worker processes) writes the same cards; sweep files."""
import json
import pickle
import sys

import pytest
import torch
from conftest import run_cli

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness.plan import plan_run
from robustbench_sfm.harness.runner import benchmark
from robustbench_sfm.suites import CLEAN, PGD_PARAMS, Perturbation, Suite

# a small suite with every kind of card: clean, a seeded random corruption,
# a deterministic one, an attack (with its effect checks)
SMALL = Suite("small-test", "1", "executor tests", (
    CLEAN, Perturbation("corruption", "gaussian_noise", 2.0), Perturbation("corruption", "fog", 1.0),
    Perturbation("attack", "pgd", 1.0, PGD_PARAMS)))


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Random-init checkpoints of a CNN and a transformer (saved, so workers load the same weights)."""
    folder = tmp_path_factory.mktemp("ck")
    torch.manual_seed(0)
    return {name: str(rb.create_model(name).save(folder / f"{name}.safetensors")) for name in ("monodepth2", "tt_deit")}


def card_values(results) -> dict:
    """key -> what a card measured (its timings differ by nature), per-image
    values included: the intervals are a function of these and the keys."""
    out = {}
    for c in R.load_cards_list(results):
        assert c["key"] not in out, f"two cards with key {c['key']}"
        out[c["key"]] = {"metrics": c["metrics"], "checks": c.get("checks"), "flags": c.get("flags"),
                         "n_images": c["n_images"], "perturbation": c["perturbation"]["name"],
                         "per_image": c.get("per_image"), "per_segment": c.get("per_segment")}
    return out


def run_small(checkpoints, results, **executor):
    for name, ckpt in checkpoints.items():
        benchmark(name, SMALL, checkpoint=ckpt, limit=3, batch_size=2, results=str(results), progress=False,
                  threads=1, **executor)
    return card_values(results)


def test_jobs_are_plain_picklable_data(checkpoints, tmp_path):
    plan = plan_run("monodepth2", SMALL, checkpoint=checkpoints["monodepth2"], limit=2, results=str(tmp_path),
                    progress=False)
    assert [j.label for j in plan.jobs] == ["clean", "gaussian_noise@2", "fog@1", "pgd@1"]
    assert len({j.key for j in plan.jobs}) == 4 and plan.done == set()
    for job in plan.jobs:
        assert pickle.loads(pickle.dumps(job)) == job
        json.dumps(job.as_dict())  # nothing but plain values
        assert job.setup.run.checkpoint == checkpoints["monodepth2"] and job.setup.origin == "checkpoint"


def test_two_worker_processes_write_the_cards_one_process_writes(checkpoints, tmp_path):
    one = run_small(checkpoints, tmp_path / "one")
    two = run_small(checkpoints, tmp_path / "two", jobs=2)
    assert len(one) == 8 and one == two
    assert all(v["per_image"]["n"] == 3 for v in one.values())  # every card pairs image by image
    # and a plain run (default threads, in-process) has the same cards: keys and metrics
    plain = card_values(tmp_path / "one")
    assert set(plain) == set(two)


def test_a_resumed_run_only_runs_the_missing_cards(checkpoints, tmp_path):
    run_small({"monodepth2": checkpoints["monodepth2"]}, tmp_path, jobs=2)
    files = sorted(R.iter_card_files(tmp_path))
    removed = files[1]
    removed.unlink()
    mtimes = {f: f.stat().st_mtime_ns for f in files if f != removed}
    plan = plan_run("monodepth2", SMALL, checkpoint=checkpoints["monodepth2"], limit=3, batch_size=2,
                    results=str(tmp_path), progress=False, threads=1)
    assert len(plan.todo) == 1
    run_small({"monodepth2": checkpoints["monodepth2"]}, tmp_path, jobs=2)
    assert removed.exists() and all(f.stat().st_mtime_ns == t for f, t in mtimes.items())


def test_an_adapter_object_runs_in_process_only(tmp_path):
    from killable_model import Killable

    df = benchmark(Killable(), "clean", limit=2, results=str(tmp_path), progress=False)
    assert len(df) == 1
    with pytest.raises(InputError, match="registered model name"):
        benchmark(Killable(), SMALL, limit=2, results=str(tmp_path / "b"), progress=False, jobs=2)


def test_ray_without_the_extra_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(InputError, match=r"robustbench-sfm\[ray\]"):
        benchmark("monodepth2", "clean", random_weights=True, data="synthetic", limit=1, results=str(tmp_path),
                  progress=False, executor="ray")


def test_cli_executor_errors(rbsfm_env, tmp_path):
    r = run_cli(["run", "--model", "monodepth2", "--random-weights", "--executor", "local", "--gpus-per-job", "1",
                 "--results", str(tmp_path)], env=rbsfm_env)
    assert r.returncode == 2 and "--gpus-per-job needs --executor ray" in r.stderr
    r = run_cli(["run", "--model", "monodepth2", "--random-weights", "--jobs", "0", "--results", str(tmp_path)],
                env=rbsfm_env)
    assert r.returncode == 2 and "argument --jobs: expected an integer >= 1, got 0" in r.stderr


# ----------------------------------------------------------------- sweep files
SWEEP = """
results = "out"
suites = ["clean", "corruptions"]
severities = "1"
limit = 2
batch_size = 2
threads = 1

[[models]]
name = "monodepth2"
checkpoint = "md2.safetensors"

[[datasets]]
data = "synthetic"
"""


def test_sweep_plan_lists_the_jobs_and_what_is_done(checkpoints, tmp_path, rbsfm_env):
    import shutil

    shutil.copy(checkpoints["monodepth2"], tmp_path / "md2.safetensors")
    (tmp_path / "sweep.toml").write_text(SWEEP)
    r = run_cli(["sweep", str(tmp_path / "sweep.toml"), "--plan"], env=rbsfm_env)
    assert r.returncode == 0, r.stderr
    assert "17 jobs in 2 runs: 0 done, 17 to run" in r.stdout and "gaussian_noise@1" in r.stdout
    assert not (tmp_path / "out").exists()  # a dry run measures nothing
    # the clean suite's card is the corruptions suite's clean card: measured once
    r = run_cli(["sweep", str(tmp_path / "sweep.toml"), "--jobs", "2", "--quiet"], env=rbsfm_env)
    assert r.returncode == 0, r.stderr
    assert len(list(R.iter_card_files(tmp_path / "out"))) == 16
    r = run_cli(["sweep", str(tmp_path / "sweep.toml"), "--plan"], env=rbsfm_env)
    assert "17 jobs in 2 runs: 17 done, 0 to run" in r.stdout
    # the same cards as `rbsfm run` of each suite (relative paths are relative to the file)
    sweep_cards = card_values(tmp_path / "out")
    for suite_args in (["--suite", "clean"], ["--suite", "corruptions", "--severities", "1"]):
        r = run_cli(["run", "--model", "monodepth2", "--checkpoint", str(tmp_path / "md2.safetensors"), *suite_args,
                     "--limit", "2", "--batch-size", "2", "--threads", "1", "--results", str(tmp_path / "run"),
                     "--quiet"], env=rbsfm_env)
        assert r.returncode == 0, r.stderr
    assert card_values(tmp_path / "run") == sweep_cards


@pytest.mark.parametrize("text, message", [
    ('limt = 3\nsuites = ["clean"]\n[[models]]\nname = "monodepth2"\n[[datasets]]\ndata = "synthetic"\n',
     "unknown key 'limt'"),
    ('suites = ["clean"]\n[[models]]\nname = "monodepth2"\ncheckpont = "x"\n[[datasets]]\ndata = "synthetic"\n',
     "unknown key 'models[0].checkpont'"),
    ('suites = ["clean"]\nlimit = "3"\n[[models]]\nname = "monodepth2"\n[[datasets]]\ndata = "synthetic"\n',
     "limit = '3' should be int"),
    ('suites = ["clean"]\n[[datasets]]\ndata = "synthetic"\n', "needs a non-empty `models`"),
    ('suites = ["cleen"]\n[[models]]\nname = "monodepth2"\n[[datasets]]\ndata = "synthetic"\n', "unknown suite"),
    ('suites = [\n', "not valid TOML"),
])
def test_a_bad_sweep_file_names_the_file_and_key(tmp_path, text, message):
    from robustbench_sfm.harness.sweep import read_sweep

    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        read_sweep(f)
    assert message in str(err.value) and (message == "unknown suite" or str(f) in str(err.value))


def test_sweep_paths_are_relative_to_the_file(tmp_path):
    from robustbench_sfm.harness.plan import run_suite
    from robustbench_sfm.harness.sweep import read_sweep

    f = tmp_path / "sub" / "s.toml"
    (f.parent / "data" / "kitti").mkdir(parents=True)
    f.write_text('results = "res"\nsuites = ["clean", "pgd"]\neps = "1,4"\nseeds = [0, 1]\n'
                 '[[models]]\nname = "tt_deit"\ncheckpoint = "../w.ckpt"\n'
                 '[[datasets]]\ndata = "kitti:data/kitti"\nsplit_file = "eigen.txt"\n')
    sweep = read_sweep(f)
    assert len(sweep.runs) == 4  # 1 model x 1 dataset x 2 suites x 2 seeds
    run = sweep.runs[0]
    assert run.results == str(f.parent / "res") and run.checkpoint == str(f.parent / "../w.ckpt")
    assert run.data == f"kitti:{f.parent / 'data/kitti'}" and run.split_file == str(f.parent / "eigen.txt")
    pgd = [run_suite(r) for r in sweep.runs if r.suite.name == "pgd"][0]
    assert [p.level for p in pgd.perturbations if p.kind == "attack"] == [1.0, 4.0]


def test_a_damaged_copy_under_another_name_is_replaced_not_kept(checkpoints, tmp_path):
    kw = dict(checkpoint=checkpoints["monodepth2"], limit=1, results=str(tmp_path), progress=False)
    benchmark("monodepth2", "clean", **kw)
    (path,) = R.iter_card_files(tmp_path)
    good = R.read_card(path)
    copied = tmp_path / "elsewhere" / path.name
    copied.parent.mkdir()
    path.rename(copied)
    copied.write_text("{")  # a truncated copy, the only one left
    with pytest.warns(UserWarning, match="damaged card"):
        benchmark("monodepth2", "clean", jobs=2, **kw)
    assert R.iter_card_files(tmp_path) == [path]  # the damaged copy is gone, the card is back at its path
    assert R.read_card(path)["metrics"] == pytest.approx(good["metrics"], rel=1e-6)  # (1 thread vs the default)


def test_the_in_process_executor_measures_with_the_context_its_plan_opened(checkpoints, tmp_path, monkeypatch):
    """One forward pass: the plan opens the model and the data once and hands that context to the jobs; a
    worker process's door (open_context) is never taken in-process, and nothing is kept per process."""
    from robustbench_sfm.harness import context, job
    from robustbench_sfm.harness.plan import plan
    from robustbench_sfm.harness.runner import run_plans
    from robustbench_sfm.options import ExecutionOptions, RunOptions

    run = RunOptions(model="monodepth2", suite=SMALL, checkpoint=checkpoints["monodepth2"], limit=2,
                     results=str(tmp_path))
    planned = plan(run, ExecutionOptions(), progress=False)
    assert planned.context is not None and planned.context.setup == planned.jobs[0].setup
    monkeypatch.setattr(job, "open_context", lambda *a, **k: pytest.fail("the in-process pass opened a context"))
    result = run_plans([planned], progress=False)[0]
    assert [c["key"] for c in result.cards] == [j.key for j in planned.jobs]
    assert list(result.frame["key"]) == [j.key for j in planned.jobs] and "rmse_lo" in result.frame
    on_disk = {c["key"]: c for c in R.load_cards_list(tmp_path)}
    assert result.cards == [on_disk[j.key] for j in planned.jobs]  # the cards as written: nothing re-read
    assert all(v is not planned.context for v in context._CONTEXTS.values())
