"""The effect checks of attack cards on hand-made tallies: what each check
concludes from the measured errors, per attack family."""
import math

from robustbench_sfm.cards import failed_checks
from robustbench_sfm.measure.attack_effects import EffectTally
from robustbench_sfm.reporting.monotone import monotone_check


def tally(**kw):
    t = EffectTally()
    for k, v in kw.items():
        setattr(t, k, list(v))
    return t


def test_an_attack_that_hurts_passes_every_check():
    t = tally(rmse_clean=[2.0, 4.0], rmse_attacked=[3.0, 6.0], rmse_noise=[2.0, 4.5], prediction_change=[1.0, 3.0],
              loss_clean=[0.1, 0.3], loss_attacked=[0.2, 0.4], loss_noise=[0.1, 0.3])
    c = t.checks("pgd")
    assert c["attack_effect"] == {"rmse_clean": 3.0, "rmse_attacked": 4.5, "ratio": 1.5,
                                  "prediction_change_rmse": 2.0, "ok": True}
    assert c["beats_uniform_noise"] == {"rmse_noise": 3.25, "rmse_attacked": 4.5, "ok": True}
    assert c["loss_rose"]["ok"] is True and math.isclose(c["loss_rose"]["loss_attacked"], 0.3)
    assert "loss_rose_depth_did_not" not in c and failed_checks(c) == []


def test_a_loss_that_rose_while_depth_did_not_is_a_finding():
    t = tally(rmse_clean=[3.0], rmse_attacked=[2.5], rmse_noise=[3.0], loss_clean=[0.1], loss_attacked=[0.2])
    c = t.checks("pgd")
    assert c["attack_effect"]["ok"] is False and math.isclose(c["attack_effect"]["ratio"], 2.5 / 3)
    assert c["beats_uniform_noise"]["ok"] is False
    assert c["loss_rose_depth_did_not"]["ok"] is False and "poor proxy" in c["loss_rose_depth_did_not"]["finding"]
    assert failed_checks(c) == ["attack_effect", "beats_uniform_noise", "loss_rose_depth_did_not"]
    # equal to noise counts as beating it (>=); a loss that did not rise is not that finding
    c = tally(rmse_clean=[3.0], rmse_attacked=[3.0], rmse_noise=[3.0], loss_clean=[0.2],
              loss_attacked=[0.2]).checks("pgd")
    assert c["beats_uniform_noise"]["ok"] is True and c["attack_effect"]["ok"] is False
    assert c["loss_rose"]["ok"] is False and "loss_rose_depth_did_not" not in c


def test_pgd_gt_has_no_loss_checks_and_flips_judge_the_target():
    c = tally(rmse_clean=[2.0], rmse_attacked=[3.0], rmse_noise=[2.0], loss_clean=[1.0],
              loss_attacked=[2.0]).checks("pgd_gt")
    assert set(c) == {"attack_effect", "beats_uniform_noise"}
    f = tally(rmse_clean=[2.0], rmse_attacked=[2.5], loss_clean=[0.5], loss_attacked=[0.3],
              loss_noise=[0.3]).checks("flip_h")
    assert f["reaches_target"] == {"target_rmse_before": 0.5, "target_rmse_after": 0.3, "ok": True}
    assert f["beats_uniform_noise"] == {"target_rmse_noise": 0.3, "target_rmse_attacked": 0.3, "ok": True}
    f = tally(loss_clean=[0.5], loss_attacked=[0.5], loss_noise=[0.4]).checks("flip_v")
    assert f["reaches_target"]["ok"] is False and f["beats_uniform_noise"]["ok"] is False
    assert f["attack_effect"]["ok"] is None and "no GT depth" in f["attack_effect"]["reason"]
    assert failed_checks(f) == ["beats_uniform_noise", "reaches_target"]


def test_without_gt_or_values_nothing_is_claimed():
    c = tally(prediction_change=[0.5, float("nan"), None]).checks("pgd")
    assert c["attack_effect"]["ratio"] is None and c["attack_effect"]["prediction_change_rmse"] == 0.5
    assert c["beats_uniform_noise"]["ok"] is None and c["loss_rose"]["ok"] is False
    f = tally().checks("flip_h")
    assert f["reaches_target"]["ok"] is False and f["beats_uniform_noise"]["ok"] is False


def test_monotone_in_eps_allows_two_percent_and_flags_bigger_drops():
    ok = monotone_check([(4.0, 5.0), (0.0, 4.0), (1.0, 4.5), (16.0, 4.91)])  # 5.0 -> 4.91: -1.8 %
    assert ok["ok"] and ok["eps"] == [0.0, 1.0, 4.0, 16.0] and ok["rmse"] == [4.0, 4.5, 5.0, 4.91]
    assert ok["tolerance"] == 0.02 and ok["drops"] == []
    bad = monotone_check([(0.0, 4.0), (1.0, 5.0), (4.0, 4.8), (8.0, None), (16.0, float("nan"))])
    assert not bad["ok"] and bad["drops"] == [{"eps": 4.0, "from": 5.0, "to": 4.8}] and bad["eps"] == [0.0, 1.0, 4.0]
    assert monotone_check([(0.0, 4.0), (1.0, 3.0)], tolerance=0.3)["ok"]
    assert failed_checks({"a": {"ok": False}, "b": {"ok": None}, "c": {"ok": True}, "d": "text"}) == ["a"]


def test_boundaries_and_wording_of_the_checks():
    # a perfect clean prediction (RMSE 0): no ratio to take, and no crash
    c = tally(rmse_clean=[0.0], rmse_attacked=[0.5], rmse_noise=[0.1]).checks("pgd")
    assert c["attack_effect"]["ratio"] is None and c["attack_effect"]["ok"] is None
    assert c["attack_effect"]["reason"] == "no GT depth: only the prediction change is measured"
    c = tally(rmse_clean=[2.0], rmse_attacked=[3.0]).checks("pgd")  # no noise measured: no verdict on it
    assert c["beats_uniform_noise"] == {"rmse_noise": None, "rmse_attacked": 3.0, "ok": None}
    c = tally(rmse_clean=[3.0], rmse_attacked=[2.0], loss_clean=[0.1], loss_attacked=[0.2]).checks("pgd")
    assert set(c["loss_rose"]) == {"loss_clean", "loss_attacked", "ok"} and c["loss_rose"]["loss_clean"] == 0.1
    assert c["loss_rose_depth_did_not"]["finding"] == (
        "the appearance loss rose but the depth error against GT did not: "
        "its self-supervised loss is a poor proxy for this model's error")
    # exactly 2 % lower is still within the tolerance
    assert monotone_check([(0.0, 100.0), (1.0, 98.0)])["ok"]
    assert not monotone_check([(0.0, 100.0), (1.0, 97.99)])["ok"]
