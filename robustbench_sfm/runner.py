"""`benchmark()`: one model, one suite, one dataset -> one result card per perturbation.

For every perturbation of the suite (clean, a corruption at a severity, an
attack at an eps) the samples are resized to the model's input size (before
corrupting, as RoboDepth does), perturbed, predicted, brought to GT size by
the dataset's protocol and scored per image. Cards are written as each
perturbation finishes and skipped when they exist, so a killed run resumes.

Randomness: every corruption draw uses a generator derived from (seed,
sample id, corruption, severity); attacks are deterministic (no random start).
Attack losses (attack_losses.py): `pgd` ascends the appearance loss with the
networks reading the perturbed target and the loss comparing clean frames;
`pgd_gt` ascends the scale-invariant log error to GT; `flip_h` / `flip_v`
descend the RMSE to the mirrored clean depth. Every attack card carries
sanity checks (non-zero gradients, determinism, loss vs noise) and effect
checks (attack_checks.py: did the prediction get worse, more than uniform
noise, monotonically in eps); failed ones are listed in its `flags` and
printed as warnings.
"""
from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

import attacks
import corruptions

from . import efficiency
from .adapter import ModelAdapter, as_adapter
from .attack_checks import EffectTally, failed_checks, monotone_check
from .attack_losses import attack_loss
from .data.sample import Sample, resize_sample
from .errors import InputError
from .evaluation import mean_metrics, predict_depth, protocol_of, score_depth
from .losses import LossConfig
from .metrics import METRIC_NAMES, intrinsics_errors
from .results import ResultsStore, card_path, flatten_card, make_card
from .suites import Perturbation, Suite, get_suite
from .trajectory import TrajectoryTally, has_trajectories

HARNESS_VERSION = "1"
PREVIEW_IMAGES = 2  # per card: inputs and disparities saved beside it for the report


# ----------------------------------------------------------------- set-up
DEMO_CHECKPOINT = "demo"  # --checkpoint demo: the synthetic-trained demo checkpoint, on any data


def resolve_model(model, checkpoint: Optional[str], data_kind: str, device: str, progress: bool,
                  random_weights: bool = False) -> tuple[ModelAdapter, str]:
    """An adapter from a name or an object, and where its weights come from:
    'checkpoint' (a file the user named), 'demo' (the cached demo checkpoint:
    the default on synthetic, `--checkpoint demo` elsewhere), 'random'
    (a bundled model with --random-weights) or 'plugin' (a plugin's own).

    A bundled model on real data needs its weights named: without them its
    numbers would come from random initialisation, so that is an input error."""
    weights = "checkpoint"
    if isinstance(model, str):
        from .registry import create_model, get_spec

        spec = get_spec(model)
        bundled = spec.source == "bundled"
        if random_weights and checkpoint is not None:
            raise InputError("--random-weights and --checkpoint exclude each other")
        if checkpoint == DEMO_CHECKPOINT or (checkpoint is None and bundled and data_kind == "synthetic"
                                             and not random_weights):
            if not bundled:
                raise InputError(f"--checkpoint demo: {spec.name} is not a bundled model, it has no demo checkpoint")
            from .training.demo_zoo import demo_checkpoint

            checkpoint, weights = str(demo_checkpoint(spec.name, progress=progress)), "demo"
        elif checkpoint is None and bundled and not random_weights:
            raise InputError(
                f"{spec.name} is a bundled model and no --checkpoint was given: on {data_kind} data its weights "
                f"would be random. Pass --checkpoint PATH (a release or your own training), --checkpoint demo "
                f"(the checkpoint trained on the synthetic world), or --random-weights for a smoke test")
        elif checkpoint is None:
            weights = "random" if bundled else "plugin"
        adapter = create_model(model, checkpoint=checkpoint)
    else:
        adapter = as_adapter(model)
        weights = "checkpoint" if checkpoint is not None else "plugin"
    if checkpoint is not None and getattr(adapter, "checkpoint_sha256", None) is None:
        from pathlib import Path

        from .models.checkpoints import file_sha256, paths_sha256

        p = Path(checkpoint)
        adapter.checkpoint_sha256 = paths_sha256(sorted(p.iterdir())) if p.is_dir() else file_sha256(p)
        adapter.checkpoint_path = str(p)
    return adapter.to(device).eval(), weights


def dataset_identity(dataset, data: str, split: str, split_file: Optional[str]) -> dict:
    """What the card says about the data, and the key string that separates
    different data under the same name (generator version, split file)."""
    kind = data.partition(":")[0]
    ident = {"name": kind, "split": split, "spec": data}
    key = kind
    if hasattr(dataset, "version"):
        ident["version"] = dataset.version()
        ident["size"] = list(dataset.size)
        key += f"@{ident['version']}@{dataset.size[0]}x{dataset.size[1]}"
    if split_file:
        with open(split_file, "rb") as f:
            ident["split_file_sha256"] = hashlib.sha256(f.read()).hexdigest()
        key += "@" + ident["split_file_sha256"][:12]
    ident["key"] = key
    return ident


def sample_rng(seed: int, sample_id: str, perturbation: Perturbation) -> np.random.Generator:
    """The generator of one sample under one perturbation (independent of order and workers)."""
    digest = hashlib.sha256(f"{seed}|{sample_id}|{perturbation.name}|{perturbation.level}".encode()).digest()
    return np.random.default_rng(np.frombuffer(digest[:16], dtype=np.uint32))


# ----------------------------------------------------------------- perturbations
@dataclass
class Batch:
    samples: list[Sample]
    images: torch.Tensor  # Bx3xHxW at the model input size
    offsets: tuple[int, ...]


def load_batch(dataset, idx: list[int], size) -> list[Batch]:
    """Samples at the model's input size, grouped so that all samples of a
    group have the same neighbours (the attack loss needs one shape)."""
    samples = [resize_sample(dataset[i], size) for i in idx]
    groups: dict[tuple, list[Sample]] = {}
    for s in samples:
        groups.setdefault(tuple(sorted(s.context)), []).append(s)
    return [Batch(g, torch.stack([s.image for s in g]), off) for off, g in groups.items()]


def corrupt_images(batch: Batch, p: Perturbation, seed: int, workers: int, offset: int = 0) -> torch.Tensor:
    """The batch's targets (offset 0), or their neighbours at `offset`,
    corrupted. A target is drawn from its own id; a neighbour from the
    target's id and the offset (ids of neighbours are not known to every
    dataset; trajectories use each frame as a target, so there every frame
    is drawn from its own id)."""
    if offset:
        imgs = [s.image_uint8(s.context[offset]) for s in batch.samples]
        rngs = [sample_rng(seed, f"{s.id}@{offset:+d}", p) for s in batch.samples]
    else:
        imgs = [s.image_uint8() for s in batch.samples]
        rngs = [sample_rng(seed, s.id, p) for s in batch.samples]
    out = corruptions.corrupt_batch(imgs, p.name, int(p.level), rngs=rngs, workers=workers)
    return torch.stack([torch.from_numpy(o).permute(2, 0, 1).float() / 255.0 for o in out])


def predict_intrinsics(model: ModelAdapter, batch: Batch, x: torch.Tensor, p: Perturbation, seed: int,
                       workers: int) -> torch.Tensor:
    """K from the perturbed target and its neighbour (+1 where it exists, as
    MT-SfMLearner takes K from the (target, next) pair): a corruption
    corrupts the neighbour too, an attack keeps it clean."""
    offset = max(batch.offsets)
    if p.kind == "corruption":
        src = corrupt_images(batch, p, seed, workers, offset)
    else:
        src = torch.stack([s.context[offset] for s in batch.samples])
    with torch.no_grad():
        return model.intrinsics(x.to(model.device), src.to(model.device)).cpu()


def uniform_noise(x: torch.Tensor, eps: float, generator: torch.Generator) -> torch.Tensor:
    radius = eps / 255.0
    noise = torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device)
    return attacks.project(x + (2 * noise - 1) * radius, x, radius)


def attack_images(model: ModelAdapter, batch: Batch, p: Perturbation, device, loss_config: LossConfig,
                  protocol, seed: int, checks: dict, tally: EffectTally) -> tuple[torch.Tensor, dict, torch.Tensor]:
    """The attacked batch, its PGD record and the depth predicted from it;
    adds this batch's effect measurements to `tally` and, on the card's first
    batch, the sanity checks to `checks`."""
    x = batch.images.to(device)
    loss_fn, targeted = attack_loss(model, batch, p.name, p.params, device, loss_config, protocol)
    adv, record = attacks.pgd(x, loss_fn, p.level, step=p.params.get("step", 1.0), targeted=targeted,
                              models=model.modules())
    if not checks:  # once per card, on its first batch
        checks["nonzero_gradients"] = attacks.check_nonzero_gradients(loss_fn, x)
        checks["deterministic"] = attacks.check_deterministic(model.depth, x)
        checks["beats_random_noise"] = attacks.check_beats_random_noise(
            loss_fn, x, adv, p.level, targeted=targeted, generator=torch.Generator().manual_seed(0))
        for c in checks.values():
            c.pop("pgd_loss", None), c.pop("random_loss", None)
    ids = ",".join(s.id for s in batch.samples)
    noisy = uniform_noise(x, p.level, torch.Generator().manual_seed(
        int.from_bytes(hashlib.sha256(f"{seed}|{ids}|noise|{p.label}".encode()).digest()[:8], "little") >> 1))
    with torch.no_grad():
        tally.loss_clean += loss_fn(x).tolist()
        tally.loss_attacked += loss_fn(adv).tolist()
        tally.loss_noise += loss_fn(noisy).tolist()
        preds = {k: predict_depth(model, v) for k, v in (("clean", x), ("adv", adv), ("noise", noisy))}
    tally.prediction_change += attacks.rmse_per_sample(preds["adv"], preds["clean"]).tolist()
    if all(s.depth_gt is not None for s in batch.samples):
        rmse = METRIC_NAMES.index("rmse")
        tally.rmse_clean += score_depth(preds["clean"], batch.samples, protocol)[:, rmse].tolist()
        tally.rmse_attacked += score_depth(preds["adv"], batch.samples, protocol)[:, rmse].tolist()
        tally.rmse_noise += score_depth(preds["noise"], batch.samples, protocol)[:, rmse].tolist()
    return adv.cpu(), record.as_dict(), preds["adv"]


def add_monotone_checks(store: ResultsStore, stubs: list[dict]) -> list[dict]:
    """Across the suite's cards: is each attack's RMSE monotone in eps (clean
    as eps 0)? Recorded on every attack card of that attack (rewritten
    atomically); returns the suite's cards."""
    cards = [c for c in map(store.lookup, stubs) if c is not None]
    clean = [c for c in cards if c["perturbation"]["kind"] == "clean"]
    clean_rmse = clean[0]["metrics"].get("rmse") if clean else None
    by_attack: dict[str, list[dict]] = {}
    for c in cards:
        if c["perturbation"]["kind"] == "attack":
            by_attack.setdefault(c["perturbation"]["name"], []).append(c)
    for group in by_attack.values():
        points = [(c["perturbation"]["level"], c["metrics"].get("rmse")) for c in group]
        if clean_rmse is not None:
            points.append((0.0, clean_rmse))
        check = monotone_check(points)
        if len(check["eps"]) < 3:  # fewer than two attacked levels (or no GT): nothing to say
            continue
        for c in group:
            if c.get("checks", {}).get("monotone_in_eps") != check:
                c.setdefault("checks", {})["monotone_in_eps"] = check
                c["flags"] = failed_checks(c["checks"])
                store.write(c)
    return cards


def write_preview(card_file, arrays: dict) -> str:
    """`<card>.preview.npz` beside the card (compressed, atomic); returns its name."""
    import os

    card_file.parent.mkdir(parents=True, exist_ok=True)
    target = card_file.with_name(card_file.name[: -len(".json")] + ".preview.npz")
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, target)
    return target.name


def _say(line: str) -> None:
    tqdm.write(line, file=sys.stderr)  # above the bars, not through them
    sys.stderr.flush()


def warn_flags(cards: list[dict]) -> None:
    for c in cards:
        if c.get("flags"):
            print(f"rbsfm: warning: {c['perturbation']['name']}@{c['perturbation']['level']:g} "
                  f"failed {', '.join(c['flags'])}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------- one card
def run_perturbation(model: ModelAdapter, dataset, indices, p: Perturbation, *, protocol, batch_size, seed, device,
                     workers, loss_config, trajectory: Optional[str] = None, bar=None) -> dict:
    """One card's measurements: depth errors per image, K errors for a model
    that learns K, the trajectory errors when ``trajectory`` (an alignment
    mode) is given, and for attacks the iterations and checks. ``bar``: a
    progress bar advanced by images."""
    rows, iterations, checks, k_rows, tally = [], [], {}, [], EffectTally()
    traj = TrajectoryTally(model, p.kind, trajectory) if trajectory else None
    preview: dict = {}
    t0 = time.perf_counter()
    for start in range(0, len(indices), batch_size):
        chunk = []  # (sample, perturbed, clean) of this chunk, put back in dataset order for the trajectory
        for batch in load_batch(dataset, indices[start : start + batch_size], model.input_size):
            if p.kind == "attack":
                x, rec, preds = attack_images(model, batch, p, device, loss_config, protocol, seed, checks, tally)
                iterations.append(rec["iterations"])
            else:
                x = batch.images if p.kind == "clean" else corrupt_images(batch, p, seed, workers)
                preds = predict_depth(model, x)
            if not preview:  # the first images of the card, for the report's qualitative panels
                k = min(PREVIEW_IMAGES, len(x))
                preview["inputs"] = (x[:k].permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)
                preview["disparity"] = (1.0 / preds[:k, 0].clamp(min=1e-3)).numpy().astype(np.float16)
            if all(s.depth_gt is not None for s in batch.samples):
                rows.append(score_depth(preds, batch.samples, protocol))
            if "intrinsics" in model.capabilities and batch.offsets:
                k_rows.append((torch.stack([s.K for s in batch.samples]),
                               predict_intrinsics(model, batch, x, p, seed, workers)))
            chunk += list(zip(batch.samples, x, batch.images))
        if traj is not None:
            order = {dataset_id: i for i, dataset_id in enumerate(s.id for s, _, _ in chunk)}
            chunk.sort(key=lambda t: (t[0].sequence, t[0].frame, order[t[0].id]))
            traj.add([c[0] for c in chunk], torch.stack([c[1] for c in chunk]), torch.stack([c[2] for c in chunk]))
        if bar is not None:
            bar.update(len(chunk))
    seconds = time.perf_counter() - t0
    metrics, n = mean_metrics(rows)
    if k_rows:
        metrics.update(intrinsics_errors(torch.cat([a for a, _ in k_rows]), torch.cat([b for _, b in k_rows])))
    out = {"metrics": metrics, "n_images": n or len(indices), "seconds": seconds}
    if traj is not None:
        pose = traj.metrics()
        if pose:
            metrics.update(pose["metrics"])
            out["pose"] = pose["info"]
            preview.update(traj.preview() or {})
    out["preview"] = preview
    if iterations:
        out["attack"] = {"iterations": int(max(iterations)), "step": p.params.get("step", 1.0),
                         "eps_01": p.level / 255.0}
    if checks:
        checks.update(tally.checks(p.name))
        out["checks"] = checks
        out["flags"] = failed_checks(checks)
    return out


def benchmark(model, suite: str | Suite = "clean", data: str = "synthetic", *, split: Optional[str] = None,
              split_file: Optional[str] = None, checkpoint: Optional[str] = None, limit: Optional[int] = None,
              results: str = "results", device: str = "cpu", batch_size: int = 4, seed: int = 0, workers: int = 0,
              protocol: Optional[str] = None, progress: bool = True, random_weights: bool = False,
              alignment: Optional[str] = None):
    """Run ``suite`` on ``model`` (a name, an adapter, or any object with
    ``depth``) over ``data``; returns a DataFrame of the suite's cards.

    checkpoint: a path, or 'demo' for a bundled model's demo checkpoint (the
    default on synthetic). A bundled model on other data without one is an
    InputError unless ``random_weights`` asks for random initialisation.

    Pose: on a split of consecutive frames with GT poses (synthetic `odom`,
    `kitti-odom`), a model with `pose` also gets trajectory errors on every
    card (trajectory.py), aligned by ``alignment`` ('scale' by default or
    '7dof'); naming ``alignment`` on a split without trajectories is an error."""
    from .data.spec import default_split, open_dataset, parse_spec
    from .energy import energy_meter

    suite = get_suite(suite) if isinstance(suite, str) else suite
    kind, _ = parse_spec(data)
    split = split or default_split(data)
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available (torch.cuda.is_available() is False)")
    adapter, weights = resolve_model(model, checkpoint, kind, device, progress, random_weights)
    kw = {"size": tuple(adapter.input_size)} if kind == "synthetic" else {}
    if split_file:
        kw["split_file"] = split_file
    dataset = open_dataset(data, split, **kw)
    proto = protocol_of(dataset, protocol)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    if n == 0:
        raise InputError(f"{data} split {split!r} has no samples")
    indices = list(range(n))
    trajectory = None
    if has_trajectories(dataset, n) and "pose" in adapter.capabilities:
        trajectory = alignment or "scale"
    elif alignment is not None:
        why = "the model has no pose" if "pose" not in adapter.capabilities else \
            f"{data} split {split!r} has no consecutive frames with GT poses (try --split odom on synthetic)"
        raise InputError(f"--alignment {alignment}: pose metrics need a trajectory, but {why}")
    ident = dataset_identity(dataset, data, split, split_file)
    model_card = {"name": adapter.name, "checkpoint_sha256": getattr(adapter, "checkpoint_sha256", None),
                  "checkpoint": getattr(adapter, "checkpoint_path", None), "weights": weights,
                  "config": adapter.config(),
                  "capabilities": sorted(adapter.capabilities)}
    loss_config = LossConfig(upsample="nearest" if adapter.config().get("depth", {}).get("type") == "mt" else "bilinear")
    protocol_card = {"name": proto.name, "version": f"{proto.name}:{proto.version};suite:{suite.version};"
                     f"harness:{HARNESS_VERSION}" + (f";pose:{trajectory}" if trajectory else ""),
                     "params": proto.metric_kwargs(), "resize": proto.resize}
    store, stubs = ResultsStore(results), []
    quiet = not progress or not sys.stderr.isatty()  # bars only on a terminal
    suite_bar = tqdm(suite.perturbations, desc=f"{adapter.name} {suite.name}", unit="card", disable=quiet)
    for i, p in enumerate(suite_bar, 1):
        stub = make_card(model=model_card, dataset={"name": ident["key"], "split": split},
                         perturbation=p.as_card(), protocol=protocol_card, seed=seed, metrics={}, n_images=0)
        stubs.append(stub)
        if store.lookup(stub) is not None:
            if progress:
                _say(f"rbsfm: [{i}/{len(suite.perturbations)}] {p.label}: card exists, skipped")
            continue
        meter = energy_meter(device)
        meter.start()
        if p.kind == "efficiency":
            t0 = time.perf_counter()
            metrics, details = efficiency.measure(adapter, device, batch=p.params["throughput_batch"],
                                                  min_seconds=p.params["min_seconds"])
            out = {"metrics": metrics, "n_images": 0, "seconds": time.perf_counter() - t0, "efficiency": details}
        else:
            with tqdm(total=n, desc=p.label, unit="img", leave=False, disable=quiet) as bar:
                out = run_perturbation(adapter, dataset, indices, p, protocol=proto, batch_size=batch_size,
                                       seed=seed, device=device, workers=workers, loss_config=loss_config,
                                       trajectory=trajectory, bar=bar)
        energy = meter.stop()
        extra = {k: out[k] for k in ("attack", "checks", "flags", "pose", "efficiency") if k in out}
        pert = p.as_card()
        if "attack" in out:
            pert["params"] = {**pert["params"], **out["attack"]}
        card = make_card(
            model=model_card, dataset={**ident, "name": ident["key"], "kind": ident["name"]},
            perturbation=pert, protocol=protocol_card, seed=seed, metrics=out["metrics"], n_images=out["n_images"],
            suite=suite.as_card(),
            timings={"seconds": out["seconds"], "ms_per_image": 1000 * out["seconds"] / max(len(indices), 1),
                     "device": str(device), "threads": torch.get_num_threads()},
            energy={**energy, "n_frames": len(indices)}, extra=extra,
        )
        card["perturbation"]["corruptions_params_hash"] = corruptions.params_hash() if p.kind == "corruption" else None
        if out.get("preview"):  # written first: a card never names a missing preview
            card["preview"] = write_preview(card_path(results, card), out["preview"])
        store.write(card)
        if progress:
            m = out["metrics"]
            parts = [f"abs_rel {m['abs_rel']:.4f} rmse {m['rmse']:.3f}"] if "abs_rel" in m else []
            if "fps_depth_b1" in m:
                parts.append(f"depth {m['fps_depth_b1']:.1f} fps (batch 1), {m['macs_depth'] / 1e9:.2f} GMACs")
            if "t_err" in m:
                parts.append(f"t_err {m['t_err']:.2f}% r_err {m['r_err']:.2f}°/100m ate {m['ate']:.4f}")
            _say(f"rbsfm: [{i}/{len(suite.perturbations)}] {p.label}: {', '.join(parts) or 'no GT'} "
                 f"({out['seconds']:.1f} s)")
    cards = add_monotone_checks(store, stubs)
    warn_flags(cards)
    return pd.DataFrame([flatten_card(c) for c in cards])
