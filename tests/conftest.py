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


@pytest.fixture(scope="session")
def tiny_train_val(tmp_path_factory):
    """(train, val) of a tiny synthetic world at 96x320, rendered once per session: the training tests' data."""
    from robustbench_sfm.data import synthetic as S

    tiny = S.SyntheticConfig(train_sequences=1, train_frames=14, val_sequences=1, val_frames=5, test_sequences=1,
                             test_samples=2, test_stride=2)
    root = tmp_path_factory.mktemp("syn")
    return (S.SyntheticDataset("train", (96, 320), tiny, root=root, progress=False),
            S.SyntheticDataset("val", (96, 320), tiny, root=root, progress=False))


def rmse_card(model: str, name: str, level, rmse, ids, weights_sha256: str, images: str | None = None) -> dict:
    """A schema-3 corruption (or clean) card of synthetic per-image RMSE values (abs rel and a1 derived from
    them), paired with other cards on ``ids``: the reporting tests' cards without a model run."""
    from robustbench_sfm import cards as C

    values = {"rmse": rmse, "abs_rel": rmse / 40, "a1": 1 - rmse / 30}
    dataset = {"name": "synthetic@v1@96x320", "split": "test", **({"images": images} if images else {})}
    c = C.make_card(model={"name": model, "weights_sha256": weights_sha256}, dataset=dataset,
                    perturbation={"kind": "clean" if name == "clean" else "corruption", "name": name, "level": level},
                    protocol={"name": "kitti_eigen", "version": "1"}, seed=0,
                    metrics={m: float(v.mean()) for m, v in values.items()}, n_images=len(rmse),
                    suite={"name": "corruptions", "version": "1"})
    c["per_image"] = {"encoding": C.ENCODING, "n": len(rmse), "ids_sha256": C.ids_sha256(ids),
                      "metrics": {m: C.encode(v) for m, v in values.items()}}
    return c


def run_cli(args, env=None, cwd=None, timeout=600):
    import subprocess

    return subprocess.run(
        [sys.executable, "-m", "robustbench_sfm", *args],
        capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout,
    )


def md_table(md: str, name: str) -> str:
    """The part of a leaderboard.md from the heading of table ``name`` (its anchor) to the next table's
    heading (or the next section)."""
    anchor = f'<a id="{name}"></a>'
    if anchor not in md:
        raise AssertionError(f"no table {name!r} in the Markdown")
    rest = md.split(anchor, 1)[1]
    for stop in ("\n### ", "\n## "):
        rest = rest.split(stop, 1)[0]
    return rest
