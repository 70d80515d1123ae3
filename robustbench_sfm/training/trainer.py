"""`rbsfm train`: self-supervised SfM training of any zoo (depth, pose) pair.

One step: colour-jittered network inputs (the loss sees the originals), the
depth network on the (randomly mirrored, then un-mirrored) target, the pose
network on (target, neighbour) pairs with its own frame-order convention,
the predicted intrinsics when the model learns them (else the dataset's K),
and the appearance loss of losses.py. Each network has its own optimiser and
step-decay schedule. Sampling order and augmentation draws are functions of
(seed, step), so a run is deterministic on CPU and resumes exactly.
"""
from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from ..data.sample import collate_samples, resize_sample
from ..errors import InputError
from ..files import atomic_path
from ..losses import appearance_loss
from ..measure.depth_scoring import evaluate_depth
from ..models.checkpoints import CheckpointError, safe_torch_load
from ..models.sfm import SfMModel
from .augment import color_jitter
from .recipes import OPTIONAL_FIELDS, RECIPE_VERSION, AdversarialTraining, CorruptionAugment, Optim, Recipe, recipe_for
from .robust import adversarial_input, corrupt_inputs, numpy_rng


@dataclass
class TrainResult:
    checkpoint: str
    steps: int
    seconds: float
    samples_per_second: float
    final_loss: float
    validation: dict = field(default_factory=dict)
    history: list = field(default_factory=list)


class _Resized(torch.utils.data.Dataset):
    """A dataset's samples at the model's input resolution (K scaled)."""

    def __init__(self, dataset, size):
        self.dataset, self.size = dataset, tuple(size)

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, i):
        return resize_sample(self.dataset[i], self.size)


def _optimizer(params, opt: Optim):
    cls = torch.optim.AdamW if opt.name == "adamw" else torch.optim.Adam
    return cls(params, lr=opt.lr, betas=opt.betas, weight_decay=opt.weight_decay)


def _pose_param_groups(model: SfMModel, recipe: Recipe):
    """The pose net's parameters; when the recipe holds the intrinsics head
    (decoder.net.4/5) for a while, the head in a group of its own."""
    if not model.learn_intrinsics or recipe.k_learn_steps is None:
        return model.pose_net.parameters()
    head = list(model.pose_net.decoder.net[4:6].parameters())
    rest = [p for p in model.pose_net.parameters() if all(p is not h for h in head)]
    return [{"params": rest}, {"params": head, "intrinsics_head": True}]


def _check_training_data(dataset, name: str) -> None:
    if len(dataset) == 0:
        raise InputError(f"training data {name} is empty")
    sample = dataset[0]
    if not sample.context:
        raise InputError(
            f"training data {name} gives no neighbouring frames (sample {sample.id}): self-supervised SfM "
            "training needs sequences (for folder data, keep \"sequence\": true)"
        )


def _steps_per_epoch(n: int, batch: int) -> int:
    return max(1, n // batch)


def _epoch_order(n: int, seed: int, epoch: int) -> torch.Tensor:
    return torch.randperm(n, generator=torch.Generator().manual_seed(seed * 100003 + epoch))


def network_inputs(batch: dict, recipe: Recipe, generator: torch.Generator) -> tuple[torch.Tensor, dict]:
    """(target, {offset: neighbour}) as the networks read them: colour-jittered
    and, with a robust recipe, corrupted (training/robust.py); the loss keeps
    the batch's own frames."""
    target, sources = batch["image"], batch["context"]
    offsets = sorted(sources)
    frames = color_jitter([target] + [sources[o] for o in offsets], generator, p=recipe.jitter_p,
                          brightness=recipe.jitter[0], contrast=recipe.jitter[1], saturation=recipe.jitter[2],
                          hue=recipe.jitter[3])
    if recipe.augment is not None:
        frames = corrupt_inputs(frames, recipe.augment, numpy_rng(generator))
    return frames[0], dict(zip(offsets, frames[1:], strict=True))


def ssl_loss(model: SfMModel, batch: dict, net_target: torch.Tensor, net_sources: dict, recipe: Recipe,
             learn_intrinsics: bool, flip: torch.Tensor | None = None, noise: torch.Generator | None = None):
    """The self-supervised loss (per sample) of the networks reading
    ``net_target`` / ``net_sources``, against the batch's clean frames; the
    depth net reads the target mirrored where ``flip`` says (output mirrored back)."""
    offsets = sorted(net_sources)
    depth_in = net_target if flip is None else torch.where(flip, net_target.flip(-1), net_target)
    disps = model.disparities(depth_in)
    if flip is not None:
        disps = [torch.where(flip, d.flip(-1), d) for d in disps]
    poses, K = {}, batch["K"]
    for o in offsets:
        out = model.pose_outputs(net_target, net_sources[o], o)
        poses[o] = out["T"]
        if learn_intrinsics and (o == max(offsets)):
            K = out["K"]  # MT-SfMLearner: K from the (target, next) pair
    return appearance_loss(batch["image"], batch["context"], disps, poses, K, config=recipe.loss,
                           identity_noise=noise)


def train_step(model: SfMModel, batch: dict, recipe: Recipe, generator: torch.Generator, learn_intrinsics: bool):
    """Forward pass of one batch; returns the per-sample loss and diagnostics.
    With adversarial training the target the networks read is first moved by
    PGD (in eval mode: the attack leaves batch-norm statistics alone) to raise this loss."""
    net_target, net_sources = network_inputs(batch, recipe, generator)
    flip = (torch.rand(net_target.shape[0], generator=generator) < recipe.flip_p).view(-1, 1, 1, 1)
    if recipe.adversarial is not None:
        model.eval()
        try:
            net_target = adversarial_input(
                net_target, lambda x: ssl_loss(model, batch, x, net_sources, recipe, learn_intrinsics)[0],
                recipe.adversarial, generator)
        finally:
            model.train()
    noise = generator if recipe.tie_break_noise else None
    return ssl_loss(model, batch, net_target, net_sources, recipe, learn_intrinsics, flip, noise)


@dataclass
class Budget:
    """How many optimiser steps a run takes, and when its schedule changes."""

    total: int
    steps_per_epoch: int
    decay_step: int  # the learning rates drop from here on
    k_from_step: int  # the intrinsics head learns from here on (0: throughout)


def resolve_recipe(model_name: str, preset: str, batch_size: int | None = None,
                   intrinsics: str | None = None) -> tuple[str, Recipe, dict, bool]:
    """(name, recipe, config, learn_k) of a training request; every input error is raised here."""
    from ..models.zoo import zoo_config
    from ..registry import get_spec

    name = get_spec(model_name).name
    try:
        recipe = recipe_for(zoo_config(name, "demo"), preset).with_(batch_size=batch_size)
    except KeyError:
        raise InputError(f"rbsfm train works on the bundled zoo models; {model_name!r} is not one") from None
    config = zoo_config(name, recipe.size)
    has_head = config["learn_intrinsics"]
    if intrinsics not in (None, "given", "learned"):
        raise InputError(f"intrinsics: expected 'given' or 'learned', got {intrinsics!r}")
    if intrinsics == "learned" and not has_head:
        raise InputError(f"{name} has no intrinsics head, so it cannot learn K; train {name}_k instead")
    return name, recipe, config, has_head if intrinsics is None else intrinsics == "learned"


def build_model(config: dict, recipe: Recipe, *, seed: int, pretrained: Sequence[str] = (),
                init: str | None = None) -> SfMModel:
    """The network pair at its starting point: seeded initialisation, then
    ImageNet weights, the recipe's forward-motion and camera priors, or a
    checkpoint of the same architecture (in that order, so a seed always
    gives the same start)."""
    torch.manual_seed(seed)
    model = SfMModel(config)
    if pretrained:
        model.load_imagenet([pretrained] if isinstance(pretrained, str) else list(pretrained))
    if recipe.pose_init_forward is not None:
        model.start_pose_at_forward_motion(recipe.pose_init_forward)
    if config["learn_intrinsics"] and recipe.k_init_focal is not None:
        model.start_intrinsics_at_prior(recipe.k_init_focal)
    if init:
        model.load_checkpoint(init)  # raises CheckpointError for another architecture
    return model


def training_data(config: dict, recipe: Recipe, data: str | None = None, split_file: str | None = None,
                  dataset=None, val_dataset=None):
    """(training samples at the model's input size, validation dataset or None)."""
    from ..data.spec import default_split, open_dataset, spec_kind

    data = data or recipe.data
    if dataset is None:
        size = tuple(config["input_size"]) if data.startswith("synthetic") else None
        kw = {"size": size} if size else {}
        if split_file:
            kw["split_file"] = split_file
        # a folder is one set of images (its one split): training reads them all
        dataset = open_dataset(data, default_split(data) if spec_kind(data) == "folder" else "train", **kw)
    _check_training_data(dataset, data)
    if val_dataset is None and data.startswith("synthetic"):
        val_dataset = open_dataset(data, "val", size=tuple(config["input_size"]))
    return _Resized(dataset, config["input_size"]), val_dataset


def step_budget(recipe: Recipe, n_samples: int, steps: int | None = None, epochs: int | None = None) -> Budget:
    """An explicit step count wins over epochs, which win over the preset's budget."""
    spe = _steps_per_epoch(n_samples, recipe.batch_size)
    if steps is not None:
        total = int(steps)
    elif epochs is not None:
        total = spe * int(epochs)
    else:
        total = recipe.steps if recipe.steps is not None else spe * (recipe.epochs or 1)
    k_from = 0 if recipe.k_learn_steps is None else max(0, total - recipe.k_learn_steps)
    return Budget(total, spe, int(round(recipe.decay_at * total)), k_from)


def resume_state(model: SfMModel, optims, out_path: Path, state_path: Path, name: str) -> tuple[int, list]:
    """(start step, loss history) of continuing ``out_path``: the weights and
    the optimisers' state are loaded from the checkpoint and its training state."""
    if not state_path.exists():
        raise InputError(f"--resume: {out_path} exists but its training state {state_path} does not")
    model.load_checkpoint(out_path)
    state = safe_torch_load(state_path)
    if state.get("model") != name or state.get("recipe_version") != RECIPE_VERSION:
        raise CheckpointError(f"{state_path}: training state of {state.get('model')!r}, not {name!r}")
    for opt, st in zip(optims, state["optimizers"], strict=True):
        opt.load_state_dict(st)
    return int(state["step"]), list(state.get("history", []))


def train(
    model_name: str,
    *,
    data: str | None = None,
    preset: str = "demo",
    out: str | None = None,
    epochs: int | None = None,
    steps: int | None = None,
    batch_size: int | None = None,
    resume: bool = False,
    init: str | None = None,
    pretrained: Sequence[str] = (),
    intrinsics: str | None = None,
    split_file: str | None = None,
    device: str = "cpu",
    seed: int = 0,
    dataset=None,
    val_dataset=None,
    progress: bool = True,
    on_step: Callable[[int, float], None] | None = None,
    augment: CorruptionAugment | None = None,
    adversarial: AdversarialTraining | None = None,
) -> TrainResult:
    """Train a zoo model; writes ``out`` (safetensors) and ``out.train.pt``
    (optimiser state, for ``resume``). Everything that can be wrong with the
    input is checked before the first step. ``augment`` / ``adversarial``:
    robust training (training/robust.py), recorded in the checkpoint."""
    name, recipe, config, learn_k = resolve_recipe(model_name, preset, batch_size, intrinsics)
    recipe = recipe.with_(augment=augment, adversarial=adversarial)
    model = build_model(config, recipe, seed=seed, pretrained=pretrained, init=init)
    train_set, val_dataset = training_data(config, recipe, data, split_file, dataset, val_dataset)
    out_path = Path(out or Path("checkpoints") / f"{name}-{recipe.preset}.safetensors")
    state_path = out_path.with_name(out_path.name + ".train.pt")
    model.to(device)
    optims = [_optimizer(model.depth_net.parameters(), recipe.depth_optim),
              _optimizer(_pose_param_groups(model, recipe), recipe.pose_optim)]
    budget = step_budget(recipe, len(train_set), steps, epochs)
    start_step, history = 0, []
    if resume and out_path.exists():
        start_step, history = resume_state(model, optims, out_path, state_path, name)

    label = f"train {name} [{recipe.preset}]"
    # a bar on a terminal only (a CI log gets the start and validation lines)
    bar = tqdm(total=budget.total, initial=start_step, desc=label, unit="step", mininterval=1.0,
               disable=not progress or not sys.stderr.isatty())
    model.train()
    t0, done_samples, loss_value = time.perf_counter(), 0, float("nan")
    step = start_step
    try:
        while step < budget.total:
            epoch, pos = divmod(step, budget.steps_per_epoch)
            order = _epoch_order(len(train_set), seed, epoch)
            idx = order[pos * recipe.batch_size : (pos + 1) * recipe.batch_size].tolist()
            batch = collate_samples([train_set[i] for i in idx])
            batch = {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in batch.items()}
            batch["context"] = {o: v.to(device) for o, v in batch["context"].items()}
            g = torch.Generator().manual_seed(seed * 1_000_003 + step)
            _set_lr(optims, recipe, _lr_factor(recipe, step, budget.decay_step), hold_k=step < budget.k_from_step)
            loss, info = train_step(model, batch, recipe, g, learn_k)
            for opt in optims:
                opt.zero_grad(set_to_none=True)
            loss.mean().backward()
            for opt in optims:
                opt.step()
            step += 1
            done_samples += len(idx)
            loss_value = float(loss.detach().mean())
            if not math.isfinite(loss_value):
                raise RuntimeError(f"training diverged at step {step}: loss {loss_value}")
            history.append((step, loss_value))
            bar.update(1)
            bar.set_postfix(loss=f"{loss_value:.4f}", samples_s=f"{done_samples / (time.perf_counter() - t0):.1f}",
                            refresh=False)
            if on_step:
                on_step(step, loss_value)
            if step % recipe.save_every == 0 or step == budget.total:
                _save(model, out_path, state_path, optims, step, history, name, recipe, seed)
            if val_dataset is not None and (step % recipe.val_every == 0) and step < budget.total and progress:
                m = evaluate_depth(model, val_dataset, limit=recipe.val_limit)
                tqdm.write(f"{label} step {step}: val abs_rel {m['abs_rel']:.4f} rmse {m['rmse']:.3f}", file=sys.stderr)
                model.train()
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    if start_step == budget.total:
        _save(model, out_path, state_path, optims, step, history, name, recipe, seed)
    val = evaluate_depth(model, val_dataset, limit=recipe.val_limit) if val_dataset is not None else {}
    model.eval()
    return TrainResult(str(out_path), step, seconds, done_samples / seconds if seconds else 0.0, loss_value, val,
                       history)


def _lr_factor(recipe: Recipe, step: int, decay_step: int) -> float:
    """The schedule at optimiser step ``step`` (0-based): linear warm-up, then
    the step decay. A function of the step alone, so a resumed run matches."""
    warm = min(1.0, (step + 1) / recipe.warmup_steps) if recipe.warmup_steps else 1.0
    return warm * (recipe.decay if step >= decay_step else 1.0)


def _set_lr(optims, recipe: Recipe, factor: float, hold_k: bool = False) -> None:
    """Learning rates of a step; with hold_k the intrinsics head's group gets 0."""
    for opt, o in zip(optims, (recipe.depth_optim, recipe.pose_optim), strict=True):
        for group in opt.param_groups:
            group["lr"] = 0.0 if hold_k and group.get("intrinsics_head") else o.lr * factor


def robust_recipe(recipe: Recipe) -> dict:
    """The robust-training part of a recipe, as the checkpoint records it (empty for plain training,
    so a plain checkpoint's bytes stay what they were)."""
    return {k: asdict(getattr(recipe, k)) for k in OPTIONAL_FIELDS if getattr(recipe, k) is not None}


def _save(model, out_path: Path, state_path: Path, optims, step, history, name, recipe: Recipe, seed) -> None:
    robust = robust_recipe(recipe)
    model.save(out_path, extra_config={"training": robust} if robust else {})
    state = {"model": name, "recipe_version": RECIPE_VERSION, "step": step, "seed": seed,
             "recipe": json.dumps(asdict(recipe), default=str), "optimizers": [o.state_dict() for o in optims],
             "history": history[-2000:]}
    with atomic_path(state_path) as tmp:
        torch.save(state, tmp)
