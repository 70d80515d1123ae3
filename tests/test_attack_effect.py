"""Attacks judged by what they do to the prediction: the paper's PGD compares
clean frames, the label-based pgd_gt hurts monotonically, flips record their
own objective, and every attack card carries effect checks and flags."""
import numpy as np
import pytest
import torch

import attacks
import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.cards import failed_checks
from robustbench_sfm.data.sample import relative_pose
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness import benchmark
from robustbench_sfm.losses import LossConfig, appearance_loss
from robustbench_sfm.measure.attack_effects import EffectTally
from robustbench_sfm.measure.attack_losses import appearance_closure, gt_error_closure, scale_invariant_log_error
from robustbench_sfm.measure.depth_scoring import protocol_of
from robustbench_sfm.measure.inputs import load_batch
from robustbench_sfm.reporting.monotone import monotone_check, with_monotone_checks
from robustbench_sfm.suites import CLEAN, FLIP_PARAMS, PGD_GT_PARAMS, PGD_PARAMS, Perturbation, Suite


class ConstantDepth(rb.ModelAdapter):
    """Depth that ignores its input (still attached to the graph)."""

    name = "constant_depth"
    input_size = (96, 320)

    def depth(self, images):
        return 10.0 + 0.0 * images[:, :1]


class PixelDepth(rb.ModelAdapter):
    """A differentiable toy with a known response: log depth moves one-for-one
    with each pixel's mean intensity, so an eps-bounded change moves log depth
    by at most eps/255 per pixel."""

    name = "pixel_depth"
    input_size = (96, 320)

    def depth(self, images):
        return 10.0 * torch.exp(4.0 * (images.mean(1, keepdim=True) - 0.5))


@pytest.fixture(scope="module")
def batch():
    ds = open_dataset("synthetic", "test", size=(96, 320))
    return load_batch(ds, [0, 1], (96, 320))[0], protocol_of(ds)


PARAMS = {"pgd": PGD_PARAMS, "pgd_gt": PGD_GT_PARAMS, "flip_h": FLIP_PARAMS}


def suite_of(name, levels):
    """clean + one attack at a few eps (a small suite keeps tests fast)."""
    return Suite(f"{name}_test", "1", "test",
                 (CLEAN, *(Perturbation("attack", name, float(e), PARAMS[name]) for e in levels)))


# ------------------------------------------------------------------ the paper's PGD compares clean frames
def test_input_blind_model_gives_the_faithful_loss_nothing_to_climb(batch):
    b, _ = batch
    model, x = ConstantDepth(), b.images
    faithful = appearance_closure(model, b, "cpu", LossConfig(), "clean")
    ablation = appearance_closure(model, b, "cpu", LossConfig(), "perturbed")
    assert not attacks.check_nonzero_gradients(faithful, x)["ok"]  # zero input gradient: flagged
    adv, _ = attacks.pgd(x, faithful, 4.0)
    assert torch.equal(adv, x) and torch.equal(faithful(adv), faithful(x))
    # the old variant (perturbed frame as its own photometric target) climbs through the pixels alone
    adv_old, _ = attacks.pgd(x, ablation, 4.0)
    assert attacks.check_nonzero_gradients(ablation, x)["ok"]
    assert (ablation(adv_old) > ablation(x) + 1e-3).all()
    assert torch.equal(model.depth(adv_old), model.depth(x))  # ... without changing the prediction


def test_depth_only_model_is_attacked_through_the_gt_poses(batch):
    b, _ = batch
    model = PixelDepth()
    loss_fn = appearance_closure(model, b, "cpu", LossConfig(), "clean")
    assert loss_fn.gt_poses
    sources = {o: torch.stack([s.context[o] for s in b.samples]) for o in b.offsets}
    poses = {o: torch.stack([relative_pose(s.context_pose_gt[o], s.pose_gt) for s in b.samples]).float()
             for o in b.offsets}
    K = torch.stack([s.K for s in b.samples])
    x = (b.images + 0.01).clamp(0, 1)
    by_hand, _ = appearance_loss(b.images, sources, None, poses, K, depths=[model.depth(x)])
    assert torch.allclose(loss_fn(x), by_hand)
    wrong, _ = appearance_loss(b.images, sources, None, {o: torch.eye(4).repeat(2, 1, 1) for o in b.offsets}, K,
                               depths=[model.depth(x)])
    assert not torch.allclose(loss_fn(x), wrong)


def test_constant_depth_model_is_flagged_on_its_pgd_cards(tmp_path, capsys):
    benchmark(ConstantDepth(), suite_of("pgd", [1, 2]), limit=2, results=str(tmp_path), progress=False)
    card = [c for c in R.load_cards_list(tmp_path) if c["perturbation"]["level"] == 2.0][0]
    assert card["perturbation"]["params"]["loss_images"] == "clean"
    assert {"nonzero_gradients", "attack_effect", "loss_rose"} <= set(card["flags"])
    assert card["checks"]["attack_effect"]["ratio"] == pytest.approx(1.0)
    assert card["checks"]["attack_effect"]["prediction_change_rmse"] == 0.0
    err = capsys.readouterr().err
    assert "warning: pgd@2 failed" in err and "nonzero_gradients" in err


# ------------------------------------------------------------------ the label-based worst case
def test_scale_invariant_log_error_by_hand():
    gt = torch.tensor([[1.0, 2.0], [4.0, 0.0]])
    mask = gt > 0
    pred = torch.tensor([[2.0, 4.0], [8.0, 5.0]])  # a pure scale of gt on valid pixels: zero
    assert float(scale_invariant_log_error(pred, gt, mask)) == pytest.approx(0.0, abs=1e-12)
    pred = torch.tensor([[1.0, 2.0], [8.0, 5.0]])  # e = (0, 0, ln 2): var = 2/9 ln^2 2
    assert float(scale_invariant_log_error(pred, gt, mask)) == pytest.approx(2 / 9 * np.log(2) ** 2, rel=1e-6)


def test_pgd_gt_needs_gt_depth(batch):
    b, proto = batch
    from dataclasses import replace

    no_gt = type(b)([replace(s, depth_gt=None) for s in b.samples], b.images, b.offsets)
    with pytest.raises(InputError, match="pgd_gt needs GT depth"):
        gt_error_closure(PixelDepth(), no_gt, "cpu", proto)


def test_pgd_gt_raises_the_gt_error_monotonically_in_eps(tmp_path):
    df = benchmark(PixelDepth(), suite_of("pgd_gt", [1, 4, 16]), limit=2, results=str(tmp_path), progress=False)
    rmse = df.sort_values("level", na_position="first")["rmse"].tolist()
    assert rmse[0] < rmse[1] < rmse[2] < rmse[3], rmse
    on_disk = R.load_cards_list(tmp_path)
    assert not any("monotone_in_eps" in (c.get("checks") or {}) for c in on_disk), "no card is rewritten"
    card = [c for c in with_monotone_checks(on_disk) if c["perturbation"]["level"] == 16.0][0]
    assert card["checks"]["attack_effect"]["ok"] and card["checks"]["attack_effect"]["ratio"] > 1.1
    assert card["checks"]["beats_uniform_noise"]["ok"] and card["checks"]["monotone_in_eps"]["ok"]
    assert card["checks"]["monotone_in_eps"]["eps"] == [0.0, 1.0, 4.0, 16.0]  # clean as eps 0, then every eps
    assert card["perturbation"]["params"]["uses_labels"] and not card["flags"]


# ------------------------------------------------------------------ flips record their own objective
def test_flip_cards_record_target_rmse_before_and_after(tmp_path):
    benchmark(PixelDepth(), suite_of("flip_h", [1, 4]), limit=2, results=str(tmp_path), progress=False)
    cards = {c["perturbation"]["level"]: c for c in R.load_cards_list(tmp_path)
             if c["perturbation"]["kind"] == "attack"}
    for eps, card in cards.items():
        reach = card["checks"]["reaches_target"]
        assert reach["ok"] and reach["target_rmse_after"] < reach["target_rmse_before"], (eps, reach)
    assert cards[4.0]["checks"]["reaches_target"]["target_rmse_after"] < cards[1.0]["checks"]["reaches_target"][
        "target_rmse_after"]


def test_a_targeted_attack_that_moves_away_from_its_target_fails():
    t = EffectTally(rmse_clean=[5.0], rmse_attacked=[6.0], rmse_noise=[5.1], prediction_change=[1.0],
                    loss_clean=[2.0], loss_attacked=[2.5], loss_noise=[2.1])
    checks = t.checks("flip_v")
    assert checks["reaches_target"] == {"target_rmse_before": 2.0, "target_rmse_after": 2.5, "ok": False}
    assert not checks["beats_uniform_noise"]["ok"] and checks["attack_effect"]["ok"]
    assert failed_checks(checks) == ["beats_uniform_noise", "reaches_target"]


def test_loss_that_rose_while_depth_did_not_is_a_named_finding():
    t = EffectTally(rmse_clean=[7.48], rmse_attacked=[7.03], rmse_noise=[7.35], prediction_change=[0.5],
                    loss_clean=[0.10], loss_attacked=[0.30], loss_noise=[0.11])
    checks = t.checks("pgd")
    assert checks["loss_rose"]["ok"] and not checks["attack_effect"]["ok"]
    assert checks["attack_effect"]["ratio"] == pytest.approx(7.03 / 7.48)
    assert failed_checks(checks) == ["attack_effect", "beats_uniform_noise", "loss_rose_depth_did_not"]


def test_monotone_check_by_hand():
    assert monotone_check([(0, 5.0), (1, 5.5), (4, 5.45), (16, 7.0)])["ok"]  # a 1% dip is within 2%
    bad = monotone_check([(0, 5.0), (4, 6.0), (16, 5.0)])
    assert not bad["ok"] and bad["drops"] == [{"eps": 16.0, "from": 6.0, "to": 5.0}]
    assert monotone_check([(16, 5.0), (0, 5.0), (4, 5.0)])["eps"] == [0.0, 4.0, 16.0]


# ------------------------------------------------------------------ demo checkpoints (slow: trains if missing)
@pytest.mark.slow
def test_pgd_gt_suite_hurts_a_demo_model(tmp_path):
    from robustbench_sfm.cli import main

    assert main(["run", "--model", "monodepth2", "--suite", "pgd-gt", "--limit", "2",
                 "--results", str(tmp_path)]) == 0
    df = R.load_cards(tmp_path)
    clean = df[df.perturbation == "clean"]["rmse"].iloc[0]
    assert df[(df.perturbation == "pgd_gt") & (df.level == 16.0)]["rmse"].iloc[0] > 1.1 * clean


def test_monotonicity_in_eps_is_judged_across_every_eps_present_never_on_one_invocation(tmp_path):
    """Two runs at different eps: the report (and the run's summary) judge the series of all the attack's
    cards of that model run; a drop beyond 2 % between eps is flagged on every card of the series."""
    import copy

    benchmark(PixelDepth(), suite_of("pgd_gt", [1]), limit=2, results=str(tmp_path), progress=False)
    benchmark(PixelDepth(), suite_of("pgd_gt", [4, 16]), limit=2, results=str(tmp_path), progress=False)
    cards = R.load_cards_list(tmp_path)
    judged = [c for c in with_monotone_checks(cards) if c["perturbation"]["kind"] == "attack"]
    assert len(judged) == 3 and all(c["checks"]["monotone_in_eps"]["eps"] == [0.0, 1.0, 4.0, 16.0] for c in judged)
    # the eps-16 card falls below eps 4: every card of the series says so, in its flags too
    low = copy.deepcopy(cards)
    e4 = next(c for c in low if c["perturbation"]["level"] == 4.0)
    next(c for c in low if c["perturbation"]["level"] == 16.0)["metrics"]["rmse"] = e4["metrics"]["rmse"] * 0.9
    bad = [c for c in with_monotone_checks(low) if c["perturbation"]["kind"] == "attack"]
    assert all("monotone_in_eps" in c["flags"] for c in bad)
    # another image set is another series: one attacked level says nothing
    alone = [copy.deepcopy(c) for c in cards if c["perturbation"]["level"] == 4.0]
    assert "monotone_in_eps" not in with_monotone_checks(alone)[0]["checks"]


def test_the_judged_monotonicity_agrees_with_every_verdict_the_committed_demo_recorded():
    """Most of the committed demo's attack cards were written when a run wrote the verdict onto them: judged now
    from the cards alone, every one of those verdicts comes out the same."""
    from conftest import ROOT

    cards = R.load_cards_list(ROOT / "reports" / "demo" / "results")
    recorded = {c["key"]: c["checks"]["monotone_in_eps"] for c in cards
                if "monotone_in_eps" in (c.get("checks") or {})}
    judged = {c["key"]: (c.get("checks") or {}).get("monotone_in_eps") for c in with_monotone_checks(cards)}
    assert len(recorded) >= 100
    for key, verdict in recorded.items():  # (a clean card of another run of the same images may differ by 1e-9)
        mine = judged[key]
        assert (mine["ok"], mine["eps"], [d["eps"] for d in mine["drops"]]) == (
            verdict["ok"], verdict["eps"], [d["eps"] for d in verdict["drops"]]), key
        assert mine["rmse"] == pytest.approx(verdict["rmse"], rel=1e-6)
