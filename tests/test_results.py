"""Result cards: schema, job keys, atomic writes (SIGKILL mid-write), loader."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from robustbench_sfm import cards
from robustbench_sfm import results as R


def card(**over):
    base = dict(
        model={"name": "m", "weights_sha256": "abc"},
        dataset={"name": "synthetic", "split": "test"},
        perturbation={"kind": "corruption", "name": "fog", "level": 5.0},
        protocol={"name": "kitti_eigen", "version": "1"},
        seed=0,
        metrics={"rmse": 4.2, "abs_rel": 0.11},
        n_images=10,
        suite={"name": "corruptions", "version": "1"},
    )
    base.update(over)
    return cards.make_card(**base)


KEY_ARGS = dict(model="m", weights_sha256="abc", dataset="synthetic", split="test",
                perturbation="fog", level=5, protocol_version="1", seed=0)


def test_job_key_is_stable_and_sensitive_to_every_field():
    k = cards.job_key(**KEY_ARGS)
    assert k == cards.job_key(**{**KEY_ARGS, "level": 5.0})  # int/float of the same level agree
    assert k == card()["key"]
    for field, other in [("model", "n"), ("weights_sha256", "abd"), ("dataset", "kitti"), ("split", "val"),
                         ("perturbation", "snow"), ("level", 4), ("protocol_version", "2"), ("seed", 1)]:
        assert cards.job_key(**{**KEY_ARGS, field: other}) != k, field


def test_write_read_and_load_dataframe(tmp_path):
    import numpy as np

    c = card(metrics={"rmse": np.float32(4.25), "abs_rel": 0.1, "nan_metric": float("nan")})
    path = R.write_card(c, tmp_path)
    assert path.name.endswith(f"-{c['key']}.json")
    raw = json.loads(path.read_text())
    assert isinstance(raw["metrics"]["rmse"], float)  # floats, not strings
    assert raw["metrics"]["nan_metric"] is None
    R.write_card(card(perturbation={"kind": "corruption", "name": "snow", "level": 5.0}), tmp_path)
    df = R.load_cards(tmp_path)
    assert len(df) == 2 and set(df["perturbation"]) == {"fog", "snow"}
    assert df["rmse"].dtype.kind == "f"
    assert R.find_card(tmp_path, c["key"]) == path
    assert R.find_card(tmp_path, "0" * 24) is None


def test_rewrite_replaces_card(tmp_path):
    p1 = R.write_card(card(metrics={"rmse": 1.0}), tmp_path)
    p2 = R.write_card(card(metrics={"rmse": 2.0}), tmp_path)
    assert p1 == p2 and R.read_card(p2)["metrics"]["rmse"] == 2.0


def test_bad_card_names_the_file(tmp_path):
    bad = tmp_path / "m" / "broken-0123.json"
    bad.parent.mkdir()
    bad.write_text('{"schema_version": 1, "key": ')
    with pytest.raises(cards.CardError, match="broken-0123.json"):
        R.load_cards(tmp_path)
    bad.write_text(json.dumps({"schema_version": 1}))
    with pytest.raises(cards.CardError, match="missing field 'key'"):
        R.load_cards(tmp_path)


def test_newer_schema_is_refused():
    c = card()
    c["schema_version"] = cards.SCHEMA_VERSION + 1
    with pytest.raises(cards.CardError, match="newer"):
        cards.validate_card(c)


WRITER = textwrap.dedent(
    """
    import os, sys, time
    from robustbench_sfm import cards, results as R
    out, block_in_write = sys.argv[1], sys.argv[2] == "block"
    payload = "x" * 30_000_000  # tens of MB per card: most of the loop is spent writing
    real_fsync = os.fsync
    def fsync(fd):
        real_fsync(fd)
        if block_in_write and i > 0:  # bytes are in the temp file, rename not done yet
            print("in-write", flush=True)
            time.sleep(60)
    os.fsync = fsync
    i = 0
    while True:
        c = cards.make_card(model={"name": "m", "weights_sha256": None},
                        dataset={"name": "synthetic", "split": "test"},
                        perturbation={"kind": "corruption", "name": f"p{i % 7}", "level": 5.0},
                        protocol={"name": "x", "version": "1"}, seed=i, metrics={"rmse": float(i)},
                        n_images=1, extra={"payload": payload})
        R.write_card(c, out)
        print(i, flush=True)
        i += 1
    """
)


def _kill_writer(out, mode, delay=0.0):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(out), mode], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "0"  # one card finished
    if mode == "block":
        assert proc.stdout.readline().strip() == "in-write"
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_sigkill_mid_write_leaves_no_half_card(tmp_path):
    out = tmp_path / "results"
    for delay in (0.03, 0.11, 0.23):  # kills at arbitrary points of the write loop
        _kill_writer(out, "free", delay)
    _kill_writer(out, "block")  # a kill certainly inside a write: temp written, not renamed
    leftovers = list(out.rglob("*.tmp"))
    assert leftovers, "the blocked writer should have left its temp file"
    files = list(R.iter_card_files(out))
    assert files
    for f in files:
        assert R.read_card(f)["metrics"]["rmse"] >= 0  # every visible card is whole, valid JSON
    assert len(R.load_cards(out)) == len(files)
