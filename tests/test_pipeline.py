"""The pipelined harness: one pass over the data for several cards, inputs
prepared ahead by worker threads, and cards identical to the sequential path."""
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

import robustbench_sfm as rb
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.harness.executors import passes
from robustbench_sfm.harness.plan import plan_run
from robustbench_sfm.losses import LossConfig
from robustbench_sfm.measure.depth_scoring import protocol_of
from robustbench_sfm.measure.passes import measure_pass
from robustbench_sfm.measure.pipeline import prepared
from robustbench_sfm.suites import CLEAN, PGD_PARAMS, Perturbation, Suite

CARDS = [CLEAN, Perturbation("corruption", "gaussian_noise", 3.0), Perturbation("corruption", "fog", 2.0),
         Perturbation("corruption", "contrast", 5.0), Perturbation("corruption", "glass_blur", 1.0)]


def _measure(model, ds, perts, workers, **kw):
    torch.manual_seed(0)
    return measure_pass(model, ds, list(range(kw.pop("n", 6))), perts, protocol=protocol_of(ds), batch_size=4,
                        seed=0, device="cpu", loss_config=LossConfig(), workers=workers, **kw)


def _same(a, b):
    assert a.metrics == b.metrics and a.n_images == b.n_images
    assert a.pose == b.pose and a.checks == b.checks
    assert sorted(a.preview) == sorted(b.preview)
    for k in a.preview:
        np.testing.assert_array_equal(a.preview[k], b.preview[k])


@pytest.mark.parametrize("name", ["monodepth2", "tt_deit_k"])
def test_a_pipelined_pass_scores_exactly_what_each_card_alone_scores(name):
    """Byte-identical metrics and previews: same draws, same batching, same order of scoring."""
    torch.manual_seed(0)
    model = rb.create_model(name).eval()
    ds = open_dataset("synthetic", "test", size=model.input_size)
    together = _measure(model, ds, CARDS, workers=2)
    for p, got in zip(CARDS, together, strict=True):
        alone = _measure(model, ds, [p], workers=0)[0]
        _same(got, alone)
        assert got.shared_pass["cards"] == len(CARDS) and got.seconds > 0
    if name.endswith("_k"):
        assert "fx_err" in together[1].metrics
        assert together[1].metrics["fx_err"] != together[0].metrics["fx_err"]
    # the corruptions changed the input the model saw (the cards are not copies of clean)
    assert len({r.metrics["rmse"] for r in together}) == len(CARDS)


def test_trajectory_cards_are_the_same_in_a_pass():
    torch.manual_seed(0)
    model = rb.create_model("monodepth2").eval()
    ds = open_dataset("synthetic", "odom", size=model.input_size)
    perts = [CLEAN, Perturbation("corruption", "shot_noise", 5.0)]
    together = _measure(model, ds, perts, workers=1, n=48, trajectory="scale")
    for p, got in zip(perts, together, strict=True):
        alone = _measure(model, ds, [p], workers=0, n=48, trajectory="scale")[0]
        assert got.metrics["ate"] == alone.metrics["ate"]  # (48 frames: no 100 m segment, t_err is NaN)
        _same(replace(got, metrics={}), replace(alone, metrics={}))
        assert got.pose["pairs"] == 47
    assert together[0].metrics["ate"] != together[1].metrics["ate"]


def test_each_chunk_is_loaded_once_and_items_come_in_order():
    loads, lock = [], threading.Lock()

    def load(k):
        with lock:
            loads.append(k)
        time.sleep(0.002 * (3 - k % 3))  # later chunks finish loading first if nothing keeps order
        return [f"chunk{k}"]

    def prep(c, batches):
        time.sleep(0.001 * ((c * 7) % 3))
        return [f"{batches[0]}-card{c}"]

    for workers in (0, 1, 3):
        loads.clear()
        items = list(prepared(5, 4, load, prep, workers=workers))
        assert [(i.chunk, i.card) for i in items] == [(k, c) for k in range(5) for c in range(4)]
        assert [i.inputs[0] for i in items] == [f"chunk{k}-card{c}" for k in range(5) for c in range(4)]
        assert sorted(loads) == list(range(5))  # once each, whichever thread asked first


def test_the_window_bounds_what_is_prepared_ahead():
    ready, peak, lock = [0], [0], threading.Lock()

    def prep(c, batches):
        with lock:
            ready[0] += 1
            peak[0] = max(peak[0], ready[0])
        return [c]

    for _item in prepared(20, 3, lambda k: [k], prep, workers=2, window=3):
        time.sleep(0.003)  # a slow consumer: the producers would run far ahead if nothing held them
        with lock:
            ready[0] -= 1
    assert peak[0] <= 3


def test_an_error_in_a_worker_reaches_the_consumer():
    def prep(c, batches):
        if batches[0] == 2 and c == 1:
            raise ValueError("corruption failed on chunk 2")
        return [c]

    got = []
    with pytest.raises(ValueError, match="chunk 2"):
        for item in prepared(4, 2, lambda k: [k], prep, workers=2):
            got.append((item.chunk, item.card))
    assert got == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0)]


def test_cheap_cards_share_a_pass_and_attacks_get_their_own(tmp_path):
    suite = Suite("p", "1", "", (*CARDS, Perturbation("attack", "pgd", 1.0, PGD_PARAMS)))
    torch.manual_seed(0)
    ckpt = rb.create_model("monodepth2").save(tmp_path / "m.safetensors")
    plan = plan_run("monodepth2", suite, checkpoint=str(ckpt), limit=2, results=str(tmp_path), progress=False)
    work = [(j, None) for j in plan.jobs]
    one = passes(work)
    assert [[j.label for j, _ in p] for p in one] == [[j.label for j in plan.jobs[:5]], ["pgd@1"]]
    two = passes(work, parts=2)
    assert sorted(len(p) for p in two) == [1, 2, 3] and sum(len(p) for p in two) == 6
    assert [len(p) for p in passes(work, max_cards=2)] == [2, 2, 1, 1]
