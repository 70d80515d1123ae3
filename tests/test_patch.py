"""The patch suite: a square texture learned in image space on a disjoint split, pasted into every frame the
networks read, measured per image against the same view with a mid-grey patch."""
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import attacks
import robustbench_sfm as rb
from robustbench_sfm import benchmark
from robustbench_sfm.measure.patch import region_metrics
from robustbench_sfm.reporting.monotone import with_monotone_checks
from robustbench_sfm.suites import CLEAN, Suite, get_suite, patch_parts, patch_perturbation, with_budget


# ----------------------------------------------------------------- the library's geometry and learner
def test_an_unrotated_patch_lands_texel_for_pixel_and_a_rotated_one_turns_with_it():
    images = torch.zeros(2, 6, 8, 10)  # two frames stacked
    texture = torch.arange(3 * 4 * 4, dtype=torch.float32).reshape(3, 4, 4) / 48
    out, mask = attacks.place(images, texture, attacks.Placement(torch.tensor([[5.0, 4.0]] * 2), 4))
    assert torch.allclose(out[0, :3, 2:6, 3:7], texture, atol=1e-6) and torch.equal(out[:, :3], out[:, 3:])
    assert float(mask[0, 0, 2:6, 3:7].min()) == pytest.approx(1.0) and float(mask.sum()) == pytest.approx(32.0)
    turned, _ = attacks.place(images[:1], texture, attacks.Placement(torch.tensor([[5.0, 4.0]]), 4,
                                                                      torch.tensor([90.0])))
    # +90 degrees turns it clockwise on screen (y points down): its first column becomes its first row, reversed
    assert torch.allclose(turned[0, :3, 2:6, 3:7], torch.rot90(texture, -1, dims=(1, 2)), atol=1e-5)
    t = texture.clone().requires_grad_(True)
    attacks.place(images, t, attacks.Placement(torch.tensor([[5.0, 4.0]] * 2), 4))[0].sum().backward()
    assert torch.allclose(t.grad, torch.full_like(t, 4.0))  # two images x two frames see every texel once


def test_the_learner_finds_the_texture_its_loss_wants_and_keeps_it_an_image():
    images = torch.zeros(4, 3, 8, 8)
    where = attacks.Placement(torch.tensor([[4.0, 4.0]] * 4), 4)

    def draw(_):
        return [(lambda t: attacks.place(images, t, where)[0],
                 lambda x: x[:, 0].flatten(1).sum(1) - x[:, 1].flatten(1).sum(1))]  # red up, green down

    texture, rec = attacks.learn_patch(draw, torch.full((3, 4, 4), 0.5), iterations=60, lr=0.05)
    assert torch.allclose(texture[0], torch.ones(4, 4)) and torch.allclose(texture[1], torch.zeros(4, 4))
    assert torch.allclose(texture[2], torch.full((4, 4), 0.5))  # blue: no gradient, never moved
    assert rec.loss[-1] > rec.loss[0] and rec.images_seen == 240 and not rec.still_moving


def test_the_natural_benign_texture_is_a_photograph_at_the_patchs_size():
    from robustbench_sfm.measure.patch import natural_texture

    t = natural_texture(18)
    assert t.shape == (3, 18, 18) and 0.0 <= float(t.min()) and float(t.max()) <= 1.0
    assert float(t.std()) > 0.05 and torch.equal(t, natural_texture(18))  # not flat; the same every time


def test_region_metrics_by_hand():
    ben = np.full((4, 4), 10.0)
    adv = ben.copy()
    adv[:2, :2] = [[12.0, 10.5], [13.0, 10.0]]  # the patch: +2, +0.5, +3, 0
    adv[3, 3] = 20.0  # outside: +100 %
    mask = np.zeros((4, 4))
    mask[:2, :2] = 1
    m = region_metrics(adv, ben, mask, 1.0)
    assert m["patch_ed"] == pytest.approx(1.375) and m["patch_ed_abs"] == pytest.approx(1.375)
    assert m["patch_erel"] == pytest.approx(0.1375) and m["patch_ra_1m"] == pytest.approx(0.5)
    assert m["patch_ra_rel25"] == pytest.approx(0.25) and m["patch_ra_rel14"] == pytest.approx(0.5)
    assert m["patch_spill"] == pytest.approx(0.25) and m["patch_success"] == 1.0
    near = region_metrics(adv, ben, mask, -1.0)  # pulled near: moving away is not the attack's doing
    assert near["patch_ra_1m"] == 0.0 and near["patch_success"] == 0.0 and near["patch_ed"] == m["patch_ed"]


# ----------------------------------------------------------------- the suite
def test_the_suite_has_both_objectives_both_placements_and_three_areas():
    suite = get_suite("patch")
    assert {(p.name, p.level) for p in suite.perturbations if p.kind == "attack"} == {
        (f"{o}{pl}", a) for o in ("patch_far", "patch_near") for pl in ("", "_drawn") for a in (1.0, 2.0, 4.0)}
    fast = next(p for p in with_budget(suite, "fast").perturbations if p.name == "patch_near_drawn_fast")
    assert patch_parts(fast.name) == ("patch_near", "drawn") and fast.params["iterations"] == 30
    assert suite.perturbations[1].params["eot"]["rotation_deg"] == [-20.0, 20.0]


def small(objective: str = "patch_far", placement: str = "fixed", area: float = 4.0, iterations: int = 30) -> Suite:
    p = patch_perturbation(objective, placement, area, "fast")
    p.params.update(iterations=iterations)
    return Suite(f"patch-{objective}", "1", "test", (CLEAN, p))


def cards_of(results: Path) -> dict:
    return {c["perturbation"]["name"]: c for c in (json.loads(f.read_text()) for f in results.rglob("*.json"))}


@pytest.fixture(scope="module")
def far_card(tmp_path_factory):
    results = tmp_path_factory.mktemp("patch")
    benchmark("monodepth2", small(), limit=16, batch_size=8, results=str(results), progress=False, threads=2)
    return results, cards_of(results)["patch_far_fast"]


def test_a_learned_patch_pushes_its_region_away_by_metres_and_beats_a_random_texture(far_card):
    _, card = far_card
    m, checks = card["metrics"], card["checks"]
    assert m["patch_ed"] > 1.0 and m["patch_ra_1m"] > 0.5, m  # the demo model's region moved by metres
    assert checks["moves_region"]["ok"] and checks["beats_random_texture"]["resolved"], checks
    assert checks["beats_random_texture"]["interval"][0] > 0
    assert m["patch_ed_vs_natural"] > 1.0  # against the second benign reference, a natural photograph, too
    # against GT: the region's error grew, the rest of the image's much less
    grew = m["patch_abs_rel_in"] - m["patch_abs_rel_in_benign"]
    assert grew > 0.05 and abs(m["patch_abs_rel_out"] - m["patch_abs_rel_out_benign"]) < grew
    assert card["attack"]["area_percent"] == 4.0 and "eps_01" not in card["attack"] and not card["flags"]


def test_a_patch_card_holds_its_printed_texture_and_per_image_region_values(far_card, monkeypatch):
    results, card = far_card
    tex = card["attack"]["patch"]["texture"]
    png = next(results.rglob(tex["file"])).read_bytes()
    assert hashlib.sha256(png).hexdigest() == tex["sha256"]
    img = np.asarray(Image.open(io.BytesIO(png)))
    side = round((0.04 * 96 * 320) ** 0.5)
    assert img.shape == (side, side, 3) and tex["side"] == side
    assert card["perturbation"]["params"]["benign"].startswith("the same placement with a mid-grey texture")
    assert card["per_image"]["n"] == 16 and "patch_ed" in card["per_image"]["metrics"]
    from robustbench_sfm.cards import validate_card

    validate_card(card)  # its means are its per-image values' means
    # a run whose card went missing reads the learned texture beside it instead of learning again
    next(results.rglob("patch_far_fast*.json")).unlink()

    def refuse(*a, **k):
        raise AssertionError("learned again")

    monkeypatch.setattr("robustbench_sfm.measure.learning.LearningSplit.draw", refuse)
    benchmark("monodepth2", small(), limit=16, batch_size=8, results=str(results), progress=False, threads=2)
    assert cards_of(results)["patch_far_fast"]["attack"]["patch"]["texture"]["sha256"] == tex["sha256"]


def test_a_model_that_cannot_see_the_patch_is_untouched_and_the_card_says_the_patch_did_nothing(tmp_path):
    from robustbench_sfm.training.demo_zoo import demo_checkpoint

    net = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", progress=False)))

    def blind(x):  # it reads only the upper half of the image: the fixed patch lies in the lower half
        keep = torch.ones_like(x)
        keep[..., x.shape[-2] // 2:, :] = 0
        return net.depth(x * keep)

    model = rb.CallableAdapter(depth=blind, modules=list(net.modules()), input_size=net.input_size, name="blind")
    benchmark(model, small(), limit=8, batch_size=8, results=str(tmp_path), progress=False, threads=2)
    card = cards_of(tmp_path)["patch_far_fast"]
    assert card["metrics"]["patch_ed_abs"] == 0.0 and card["metrics"]["patch_success"] == 0.0
    assert card["flags"] == ["beats_random_texture", "moves_region"]
    assert card["checks"]["beats_random_texture"]["mean_difference_m"] == 0.0


def test_the_region_change_must_grow_with_the_patch_area():
    def card(level, ed):
        return {"perturbation": {"kind": "attack", "name": "patch_near", "level": level, "params": {"patch": True}},
                "metrics": {"patch_ed": ed}, "checks": {}, "flags": [], "seed": 0,
                "protocol": {"version": "kitti_eigen:1;suite:1;harness:1"},
                "model": {"name": "m", "weights_sha256": "w"}, "dataset": {"name": "d", "split": "test"}}

    grows = with_monotone_checks([card(1.0, -0.5), card(2.0, -1.0), card(4.0, -2.0)])
    assert all(c["checks"]["grows_with_area"]["ok"] for c in grows) and "monotone_in_eps" not in grows[0]["checks"]
    falls = with_monotone_checks([card(1.0, -0.5), card(2.0, -0.1), card(4.0, -2.0)])
    assert falls[1]["flags"] == ["grows_with_area"]
    assert falls[1]["checks"]["grows_with_area"]["drops"] == [{"area_percent": 2.0, "from": 0.5, "to": 0.1}]


def test_the_report_shows_the_region_metrics_with_intervals_and_the_page_has_the_table(far_card, tmp_path):
    from robustbench_sfm.reporting.report import render_report

    results, card = far_card
    render_report(str(results), str(tmp_path / "rep"))
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    table = md.split('<a id="patch"></a>')[1].split("###")[0]
    row = next(line for line in table.splitlines() if line.startswith("| monodepth2"))
    assert f"{card['metrics']['patch_ed']:.3f}" in row and f"{card['metrics']['patch_ed_random']:.3f}" in row
    assert "[" in row
    assert 'id="patch"' in (tmp_path / "rep" / "index.html").read_text()


def test_the_frame_K_is_predicted_from_carries_the_patch_at_the_targets_place_and_a_drawn_place_is_the_images():
    from robustbench_sfm.measure.inputs import Batch
    from robustbench_sfm.measure.patch import patch_source, placements

    class S:
        def __init__(self, i):
            self.id, self.context = f"s{i}", {}

    texture = torch.ones(3, 10, 10)
    for placement in ("fixed", "drawn"):
        p = patch_perturbation("patch_far", placement, 4.0, "fast")
        p = type(p)(p.kind, p.name, p.level, p.params, {"patch": texture})
        batch = Batch([S(0), S(1)], torch.zeros(2, 3, 96, 320), (1,))
        out = patch_source(p, batch, torch.zeros(2, 3, 96, 320), seed=0)
        assert float(out.sum()) == pytest.approx(2 * 3 * 100)
        assert float(out[:, :, :48].sum()) == 0.0  # in the lower half
        again = patch_source(p, Batch([S(1)], torch.zeros(1, 3, 96, 320), (1,)), torch.zeros(1, 3, 96, 320), 0)
        assert torch.equal(again[0], out[1])  # an image's place is its own, whatever its batch
    drawn = placements(p, 2, (96, 320), [torch.Generator().manual_seed(k) for k in (1, 2)])
    assert not torch.equal(drawn[0], drawn[1])


def test_the_reports_panel_shows_the_patched_view_where_the_patch_is(far_card, tmp_path, monkeypatch):
    from robustbench_sfm.reporting import figures
    from robustbench_sfm.reporting.report import render_report

    results, card = far_card
    clean = cards_of(results)["clean"]
    shown = {}
    real = figures.qualitative_panel

    def capture(rows, title, stem):
        shown.update({label: image for label, image, _ in rows})
        return real(rows, title, stem)

    monkeypatch.setattr(figures, "qualitative_panel", capture)
    render_report(str(results), str(tmp_path / "rep"))
    patched, plain = shown["patch_far_fast@4"], shown["clean"]
    side = card["attack"]["patch"]["texture"]["side"]
    y0, x0 = round(3 * 96 / 4 - side / 2), round(320 / 2 - side / 2)
    differs = np.abs(patched.astype(int) - plain.astype(int)).sum(-1) > 0
    assert differs[y0:y0 + side, x0:x0 + side].mean() > 0.5  # (a texel may match the scene it covers)
    outside = differs.copy()
    outside[y0:y0 + side, x0:x0 + side] = False
    assert not outside.any()  # the view is the clean one but for the patch
    assert clean["preview"] and card["preview"]


def test_a_patch_another_model_learned_is_measured_as_a_transfer_and_the_white_box_beats_it(far_card, tmp_path):
    import shutil

    from robustbench_sfm.errors import InputError

    results = tmp_path / "results"
    shutil.copytree(far_card[0], results)  # monodepth2's white-box card and its learned texture
    with pytest.raises(InputError, match="run `rbsfm run --model tc --suite patch-patch_far"):
        benchmark("monodepth2", small(), limit=16, batch_size=8, results=str(results), progress=False,
                  transfer_from="tc")
    benchmark("tc", small(), limit=16, batch_size=8, results=str(results), progress=False, threads=2)
    benchmark("tc", small(), limit=16, batch_size=8, results=str(results), progress=False, threads=2,
              transfer_from="monodepth2")
    by = {(c["model"]["name"], c["perturbation"]["name"]): c for c in
          (json.loads(f.read_text()) for f in results.rglob("*.json"))}
    source, moved = by[("monodepth2", "patch_far_fast")], by[("tc", "patch_far_fast_from_monodepth2")]
    white = by[("tc", "patch_far_fast")]
    assert moved["perturbation"]["params"]["transfer_from"]["card"] == source["key"]
    assert moved["attack"]["patch"]["texture"]["sha256"] == source["attack"]["patch"]["texture"]["sha256"]
    assert white["metrics"]["patch_ed"] > moved["metrics"]["patch_ed"] + 1.0  # white box beats transfer
    assert moved["key"] != white["key"]
    from robustbench_sfm.reporting.report import render_report

    render_report(str(results), str(tmp_path / "rep"))
    table = (tmp_path / "rep" / "leaderboard.md").read_text().split('<a id="transfer"></a>')[1].split("###")[0]
    row = next(line for line in table.splitlines() if line.startswith("| tc"))
    assert f"{white['metrics']['patch_ed']:.3f}" in row and f"{moved['metrics']['patch_ed']:.3f}" in row
    with pytest.raises(InputError, match="the model under test itself"):
        benchmark("tc", small(), limit=16, results=str(results), progress=False, transfer_from="tc")
