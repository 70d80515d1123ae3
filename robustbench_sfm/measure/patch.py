"""The `patch` suite: one square texture per (model, objective, placement, area), learned in image space on a
split disjoint from the one measured and pasted into every frame the networks read (docs/PROTOCOLS.md §8.9).

Learning (`learn`): Adam on the texture (attacks.learn_patch) from mid-grey, each sample of each batch under its
own expectation-over-transformations draw (rotation ±20°, scale ±10 %, brightness ±0.05, contrast 0.9-1.1; and
its position where the placement is drawn), from a generator seeded by (seed, card label). The objective is the
mean log depth over the patch's pixels, ascended (`patch_far`: pushed away) or descended (`patch_near`).

Measuring (`patch_images`): the texture is evaluated as the 8-bit image a printer would get (the PNG beside the
card), untransformed, at the placement's position (fixed, or drawn per image from the image's own generator).
The reference is the same view with a mid-grey patch, never the unpatched view, so occluding the scene is not
counted as the attack's doing; the signed E_d against a natural photograph's patch is measured too (the second
benign reference), and a uniform random texture of the same size beside them as the floor.
Depth is brought to metres as the protocol scores it (per image, the benign view's median ratio to GT where the
protocol median-scales; x5.4 for a stereo release) before the region metrics (`region_metrics`), per image:
E_d signed and absolute (m), E_rel, R_a (the share of the region moved more than 1 m, 0.25 and 0.14 relative in the
attack's direction), spill (pixels outside the patch changed by more than 0.25 relative, over the patch's area),
success (R_a(1 m) >= 0.5), the random texture's signed E_d and the learned patch's signed E_d against the natural one;
and against GT (at its size) abs rel and RMSE inside the patch's region and abs rel outside it, patched and benign.
"""
from __future__ import annotations

import functools
import hashlib
import math

import numpy as np
import torch

import attacks

from ..metrics import METRIC_NAMES, resize_depth
from ..suites import PATCH_EOT, PATCH_SIGNS, Perturbation, patch_parts
from .depth_scoring import predict_depth
from .frames import clean_input, for_batch
from .inputs import Batch, sample_generators
from .learning import LearningSplit, thinned

SIGNS = PATCH_SIGNS
#: per-image region metrics of a patch card, in its metrics and per-image values
PATCH_METRICS = ("patch_ed", "patch_ed_abs", "patch_erel", "patch_ra_1m", "patch_ra_rel25", "patch_ra_rel14",
                 "patch_spill", "patch_success", "patch_ed_random", "patch_ed_vs_natural",
                 # against GT inside / outside the target region, the patched and the benign view
                 "patch_abs_rel_in", "patch_abs_rel_in_benign", "patch_rmse_in", "patch_rmse_in_benign",
                 "patch_abs_rel_out", "patch_abs_rel_out_benign")
GREY = 0.5


@functools.lru_cache(maxsize=8)
def natural_texture(side: int) -> torch.Tensor:
    """The second benign reference: a natural photograph (scikit-image's `coffee`, its centre square) at the
    patch's size, area-averaged: a printed picture with a picture's statistics, not an optimised one."""
    import cv2
    from skimage import data

    img = data.coffee()
    h, w = img.shape[:2]
    k = min(h, w)
    crop = img[(h - k) // 2:(h - k) // 2 + k, (w - k) // 2:(w - k) // 2 + k]
    small = cv2.resize(crop, (side, side), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(small.astype(np.float32) / 255.0).permute(2, 0, 1).contiguous()


def is_patch(p: Perturbation) -> bool:
    return bool(p.params.get("patch")) and patch_parts(p.name) is not None


def side_of(p: Perturbation, size: tuple[int, int]) -> int:
    """The square's side in pixels at the model's input size: its area is the level's share of the image."""
    h, w = size
    return max(2, round(math.sqrt(float(p.level) / 100.0 * h * w)))


def placements(p: Perturbation, n: int, size: tuple[int, int], generators: list[torch.Generator] | None
               ) -> torch.Tensor:
    """n centres (x, y) in pixels, the square's corner on a pixel corner: fixed at (W/2, 3H/4), or drawn over
    the lower half where it fits, one generator per image."""
    h, w = size
    s = side_of(p, size)
    if patch_parts(p.name)[1] == "fixed" or generators is None:
        x0, y0 = round(w / 2 - s / 2), min(round(3 * h / 4 - s / 2), h - s)
        return torch.tensor([[x0 + s / 2, y0 + s / 2]] * n, dtype=torch.float32)
    lo = h // 2
    out = []
    for g in generators:
        x0 = int(torch.randint(0, w - s + 1, (1,), generator=g))
        y0 = int(torch.randint(lo, max(lo, h - s) + 1, (1,), generator=g))
        out.append([x0 + s / 2, y0 + s / 2])
    return torch.tensor(out, dtype=torch.float32)


def region_loss(model, mask: torch.Tensor, sign: float):
    """loss_fn(x): per sample, ``sign`` x the mean log depth over the mask (weighted by its coverage)."""
    weight = mask.flatten(1)
    total = weight.sum(1).clamp(min=1e-6)

    def loss_fn(x):
        logd = torch.log(model.depth(x).clamp(min=1e-3)).flatten(1)
        return sign * (logd * weight).sum(1) / total

    return loss_fn


def _generator(seed: int, *tags) -> torch.Generator:
    digest = hashlib.sha256("|".join([str(seed), *map(str, tags)]).encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(digest[:8], "little") >> 1)


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def learn(model, dataset, n: int, p: Perturbation, *, seed: int, device, protocol) -> tuple[torch.Tensor, dict]:
    """(the texture 3 x s x s, the learning record) of ``p`` on the first ``n`` samples of ``dataset``."""
    del protocol  # the objective reads no labels
    split = LearningSplit(dataset, n, model.input_size, int(p.params["batch"]), seed, p.label)
    objective, placement = patch_parts(p.name)
    side, sign = side_of(p, split.size), SIGNS[objective]
    g = _generator(seed, "patch-eot", p.label)
    eot = PATCH_EOT

    def draw(_: int):
        out = []
        for b in split.draw():
            m = for_batch(model, b)
            x = clean_input(m, b).to(device)
            k = len(x)
            where = attacks.Placement(
                placements(p, k, split.size, [g] * k if placement == "drawn" else None), side,
                _uniform(k, *eot["rotation_deg"], g), _uniform(k, *eot["scale"], g))
            brightness, contrast = _uniform(k, *eot["brightness"], g), _uniform(k, *eot["contrast"], g)
            _, mask = attacks.place(x, torch.full((3, side, side), GREY), where)
            out.append((lambda t, x=x, where=where, br=brightness, co=contrast:
                        attacks.place(x, attacks.recoloured(t, br.to(t.device), co.to(t.device)), where)[0],
                        region_loss(m, mask, sign)))
        return out

    texture, rec = attacks.learn_patch(draw, torch.full((3, side, side), GREY), iterations=int(p.params["iterations"]),
                                       lr=float(p.params["lr"]), models=model.modules())
    record = {**rec.as_dict(), "objective": objective, "placement": placement, "loss_curve": thinned(rec.loss)}
    return texture.cpu(), record


def printed(texture: torch.Tensor) -> torch.Tensor:
    """The texture (or a view) as an 8-bit image holds it (what is evaluated: the PNG beside the card; a rendered
    view rounded as the renderer rounds)."""
    return (texture.clamp(0, 1) * 255).round() / 255


def png_bytes(texture: torch.Tensor) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    arr = (printed(texture).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


# ----------------------------------------------------------------- measuring
def region_metrics(adv: np.ndarray, ben: np.ndarray, mask: np.ndarray, sign: float) -> dict:
    """The region metrics of one view (depths in metres at network resolution, ``mask`` the patch's pixels)."""
    inside = mask > 0.5
    change = adv - ben
    rel = change / np.maximum(ben, 1e-6)
    area = max(int(inside.sum()), 1)
    out = {"patch_ed": float(change[inside].mean()), "patch_ed_abs": float(np.abs(change[inside]).mean()),
           "patch_erel": float(np.abs(rel[inside]).mean()),
           "patch_ra_1m": float((sign * change[inside] > 1.0).mean()),
           "patch_ra_rel25": float((sign * rel[inside] > 0.25).mean()),
           "patch_ra_rel14": float((sign * rel[inside] > 0.14).mean()),
           "patch_spill": float((np.abs(rel[~inside]) > 0.25).sum() / area)}
    out["patch_success"] = float(out["patch_ra_1m"] >= 0.5)
    return out


def gt_errors(adv: np.ndarray, ben: np.ndarray, gt: np.ndarray, region: np.ndarray, scale: float, protocol,
              where: str = "both") -> dict:
    """abs rel and RMSE against GT inside the target region and abs rel outside it (``where``: "out" for the
    outside alone), of the patched and the benign view (depths in metres at GT's size, ``scale`` the factor that
    brought both there: the benign view's), on the protocol's valid pixels and caps; NaN where none is valid."""
    fixed = protocol.with_(median_scaling=False, scale=1.0, affine_inverse=False)
    abs_rel, rmse = METRIC_NAMES.index("abs_rel"), METRIC_NAMES.index("rmse")
    out = {}
    for side, keep in (("in", region), ("out", ~region)):
        if where != "both" and side != where:
            continue
        for depth, suffix in ((adv, ""), (ben, "_benign")):
            row = fixed.per_image(gt * keep, depth / max(scale, 1e-12), scale=scale)[0]
            out[f"patch_abs_rel_{side}{suffix}"] = float(row[abs_rel])
            if side == "in":
                out[f"patch_rmse_in{suffix}"] = float(row[rmse])
    return out


def to_metres(preds: torch.Tensor, benign: torch.Tensor, batch: Batch, protocol) -> torch.Tensor:
    """Per image the factor the protocol brings the benign prediction to metres by: its median ratio to GT on
    the valid pixels where the protocol median-scales (1 where it has no GT), else its fixed scale (x5.4 stereo)."""
    if not protocol.median_scaling:
        return torch.full((len(preds),), float(protocol.scale))
    out = []
    for ben, s in zip(benign, batch.samples, strict=True):
        if s.depth_gt is None:
            out.append(1.0)
            continue
        gt = s.depth_gt[0].numpy()
        valid = protocol.valid_mask(gt)
        pred = resize_depth(ben[None], gt.shape, protocol.resize)[0, 0].numpy()
        out.append(float(np.median(gt[valid]) / max(np.median(pred[valid]), 1e-6)) if valid.any() else 1.0)
    return torch.tensor(out)


class PatchTally:
    """One patch card's region metrics per image (by run position); ``sign``: the attack's direction; ``metrics``:
    the per-image values kept (a patch-3d card keeps more: measure/patch3d.py)."""

    def __init__(self, sign: float, metrics: tuple[str, ...] = PATCH_METRICS):
        self.sign, self.metrics = sign, metrics
        self.values: dict[int, dict] = {}

    def state(self) -> dict:
        return {"values": {int(k): v for k, v in self.values.items()}}

    def restore(self, state: dict) -> None:
        self.values = {int(k): dict(v) for k, v in state.get("values", {}).items()}

    def per_image(self, n: int) -> dict[str, np.ndarray]:
        return {m: np.array([self.values.get(i, {}).get(m, np.nan) for i in range(n)]) for m in self.metrics}

    def checks(self, n: int) -> dict:
        """moves_region: the region moved in the attack's direction on average; beats_random_texture: the paired
        per-image difference to a random texture of the same size, with its 95 % interval, excludes 0."""
        from ..reporting.intervals import mean_interval

        values, sign = self.per_image(n), self.sign
        ed = sign * values["patch_ed"]
        diff = ed - sign * values["patch_ed_random"]
        iv = mean_interval(diff[np.isfinite(diff)], key="patch-vs-random")
        moved = float(np.nanmean(ed)) if np.isfinite(ed).any() else None
        return {"moves_region": {"mean_ed_in_direction_m": moved, "ok": None if moved is None else moved > 0},
                "beats_random_texture": {"mean_difference_m": iv.estimate, "interval": [iv.lo, iv.hi],
                                         "resolved": bool(iv.available and iv.lo > 0), "images": int(iv.n),
                                         "ok": None if not iv.available else iv.estimate > 0}}


def random_texture(p: Perturbation, side: int, seed: int) -> torch.Tensor:
    return torch.rand(3, side, side, generator=_generator(seed, "patch-random", p.label))


def patch_images(model, batch: Batch, p: Perturbation, device, protocol, seed: int, tally: PatchTally,
                 checks: dict) -> tuple[torch.Tensor, dict, torch.Tensor]:
    """The patched batch (every frame read), its record and the depth predicted from it; adds each image's region
    metrics to ``tally`` and, on the card's first batch, the sanity checks to ``checks``."""
    x = clean_input(model, batch).to(device)
    size = tuple(x.shape[-2:])
    texture = p.locators["patch"]
    side = int(texture.shape[-1])
    sign = tally.sign
    where = attacks.Placement(placements(p, len(x), size, image_generators(p, batch, seed)), side)
    adv, mask = attacks.place(x, texture, where)
    ben, _ = attacks.place(x, torch.full_like(texture, GREY), where)
    rnd, _ = attacks.place(x, random_texture(p, side, seed), where)
    nat, _ = attacks.place(x, natural_texture(side), where)
    if not checks:
        loss_fn = region_loss(model, mask, sign)
        checks["nonzero_gradients"] = attacks.check_nonzero_gradients(loss_fn, adv)
        checks["deterministic"] = attacks.check_deterministic(model.depth, adv)
    with torch.no_grad():
        d_adv, d_ben, d_rnd, d_nat = (predict_depth(model, v) for v in (adv, ben, rnd, nat))
    scale = to_metres(d_adv, d_ben, batch, protocol).view(-1, 1, 1, 1)
    a, b, r, nt = (v.cpu() * scale for v in (d_adv, d_ben, d_rnd, d_nat))
    for i, (pos, s) in enumerate(zip(batch.positions, batch.samples, strict=True)):
        m = mask[i, 0].cpu().numpy()
        vals = region_metrics(a[i, 0].numpy(), b[i, 0].numpy(), m, sign)
        vals["patch_ed_random"] = region_metrics(r[i, 0].numpy(), b[i, 0].numpy(), m, sign)["patch_ed"]
        vals["patch_ed_vs_natural"] = region_metrics(a[i, 0].numpy(), nt[i, 0].numpy(), m, sign)["patch_ed"]
        if s.depth_gt is not None:  # against GT at its own size: the patch's region there, nearest
            gt = s.depth_gt[0].numpy()
            at_gt = [resize_depth(v[i : i + 1], gt.shape, protocol.resize)[0, 0].numpy() for v in (a, b)]
            region = torch.nn.functional.interpolate(mask[i : i + 1].float().cpu(), size=gt.shape,
                                                     mode="nearest")[0, 0].numpy() > 0.5
            vals.update(gt_errors(*at_gt, gt, region, float(scale[i]), protocol))
        tally.values[int(pos)] = vals
    return adv.cpu(), {"iterations": int(p.params["iterations"])}, d_adv


def patch_source(p: Perturbation, batch: Batch, source: torch.Tensor, seed: int) -> torch.Tensor:
    """The frame K is predicted from, with the patch at the target's place."""
    texture = p.locators["patch"]
    where = attacks.Placement(placements(p, len(source), tuple(source.shape[-2:]), image_generators(p, batch, seed)),
                              int(texture.shape[-1]))
    return attacks.place(source, texture, where)[0]


def image_generators(p: Perturbation, batch: Batch, seed: int) -> list[torch.Generator] | None:
    """Each image's own generator of its drawn position (None: a fixed placement)."""
    return sample_generators(seed, batch, "patch", p.label) if patch_parts(p.name)[1] == "drawn" else None
