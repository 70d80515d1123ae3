"""Training recipes: the papers' (`paper`) and the CPU demo (`demo`).

paper (docs/PROTOCOLS.md §3): 640x192; Adam 1e-4 for CNN (Monodepth2) networks,
AdamW 1e-5 (weight decay 0) for transformer networks, betas (0.9, 0.999),
each network with its own optimiser; x0.1 after 15 of 20 epochs; batch 12
(8 with PVT); colour jitter on network inputs (p 0.5, or 1.0 with a
transformer depth net, as MT-SfMLearner); horizontal flip of the depth-net
input with the output flipped back. The loss follows the depth network's
paper: Monodepth2 (bilinear upsampling, tie-break noise) or MT-SfMLearner
(nearest upsampling, no noise).

demo: the demo-size models at 96x320 on `synthetic`, a fixed number of steps
sized to finish in a few minutes on two CPU cores, with larger learning rates
(no ImageNet initialisation is available offline).

Robust training (either preset; training/robust.py applies them): a
`CorruptionAugment` corrupts the networks' inputs (never the frames the
photometric loss compares), an `AdversarialTraining` trains on a PGD
perturbation of the target frame that raises the self-supervised loss.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import InputError
from ..losses import LossConfig

RECIPE_VERSION = "6"  # 6: MT-SfMLearner pose channels read as [r, t] (the forward-motion start moved)
DEMO_STEPS = 500
DEMO_STEPS_TT_K = 700  # T,T pairs that learn K (tt_deit_k: abs rel 0.31 at 500 steps, 0.29 at 700)
DEMO_FORWARD_PRIOR = 0.01  # T,T and learned-K pose nets start at 1 cm forward per frame (depth-net units)
DEMO_FOCAL_PRIOR = 0.6  # learned-K demo models start at fx = fy = 0.6 W ...
DEMO_K_LEARN_STEPS = 200  # ... and learn K over the last 200 steps


@dataclass(frozen=True)
class Optim:
    name: str  # adam | adamw
    lr: float
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0


@dataclass(frozen=True)
class CorruptionAugment:
    """Training-time corruption of the network inputs: per sample, with
    probability ``p``, one of ``names`` at a severity drawn from ``severities``
    (inclusive), the same draw for all of a sample's frames (as the benchmark
    corrupts them); with ``augmix``, AugMix's mix instead (Hendrycks et al.
    2020): a Dirichlet-weighted sum of ``width`` chains of 1-3 corruptions,
    blended with the clean input by a Beta(1, 1) weight."""

    names: tuple[str, ...]
    p: float = 0.5
    severities: tuple[int, int] = (1, 5)
    augmix: bool = False
    width: int = 3

    def __post_init__(self):
        import corruptions

        unknown = [n for n in self.names if n not in (*corruptions.NAMES, *corruptions.EXTRA_NAMES)]
        if not self.names or unknown:
            raise InputError(f"--augment: unknown corruption {unknown[0] if unknown else '(none given)'!r}; "
                             f"valid: a family ({', '.join(AUGMENT_FAMILIES)}) or names from `rbsfm suites`")
        lo, hi = self.severities
        if not (1 <= lo <= hi <= 5) or not (0 < self.p <= 1) or self.width < 1:
            raise InputError(f"--augment: severities {lo}-{hi} must lie in 1-5, p {self.p} in (0, 1], "
                             f"width {self.width} >= 1")


@dataclass(frozen=True)
class AdversarialTraining:
    """Train on adversarial inputs: ``steps`` sign-gradient steps of size
    2.5 eps / steps (Madry et al.'s rule) from a random start in the L-inf
    ball of ``eps`` (0-255 units) around the target frame, ascending the
    self-supervised loss of the current networks (the paper's PGD objective:
    the loss compares the clean frames); the networks then train on it."""

    eps: float
    steps: int = 2

    def __post_init__(self):
        if not (0 < self.eps <= 255) or self.steps < 1:
            raise InputError(f"--adversarial-eps {self.eps} must lie in (0, 255] and --adversarial-steps "
                             f"{self.steps} be >= 1")


#: the corruption families a user names with --augment (docs/PROTOCOLS.md §6)
AUGMENT_FAMILIES = ("noise", "blur", "weather", "digital")


def corruption_augment(spec: str, **kw) -> CorruptionAugment:
    """--augment SPEC: a family (noise, blur, weather, digital) or comma-separated corruption names."""
    import corruptions

    names = tuple(n for part in spec.split(",") if part.strip()
                  for n in (corruptions.GROUPS.get(part.strip()) or (part.strip(),)))
    return CorruptionAugment(names, **kw)


@dataclass(frozen=True)
class Recipe:
    preset: str
    size: str
    data: str
    batch_size: int
    depth_optim: Optim
    pose_optim: Optim
    epochs: int | None = None
    steps: int | None = None
    decay_at: float = 0.75  # fraction of the run after which the LR drops
    decay: float = 0.1
    warmup_steps: int = 0  # learning rates ramp linearly from 0 over these first steps
    # Starting points for training from scratch (demo): the pose net's forward
    # motion per frame, and for learned-K models the initial K (principal
    # point at the centre, fx = fy = k_init_focal * W), held until only the
    # last k_learn_steps of the run are left (None: K learns throughout).
    pose_init_forward: float | None = None
    k_init_focal: float | None = None
    k_learn_steps: int | None = None
    jitter_p: float = 0.5
    jitter: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.1)
    flip_p: float = 0.5
    loss: LossConfig = field(default_factory=LossConfig)
    tie_break_noise: bool = True
    val_every: int = 500
    val_limit: int | None = 100
    save_every: int = 500
    workers: int = 0
    augment: CorruptionAugment | None = None  # robust training (None: as the papers train)
    adversarial: AdversarialTraining | None = None


    def with_(self, **kw) -> Recipe:
        return replace(self, **{k: v for k, v in kw.items() if v is not None})

    def fields_for_key(self) -> dict:
        """The recipe as a key sees it: the robust-training fields only when set,
        so that every plain recipe keeps the key (and the shipped weights) it had."""
        from dataclasses import asdict

        return {k: v for k, v in asdict(self).items() if k not in OPTIONAL_FIELDS or v is not None}


OPTIONAL_FIELDS = ("augment", "adversarial")


def _is_transformer(net_cfg: dict) -> bool:
    return net_cfg["type"] == "mt"


#: the known-answer models' robust recipes (models/zoo.py KNOWN_ANSWERS): name -> what its recipe adds; as plain
#: values, so importing this module imports no corruption code (the listings stay light)
KNOWN_ANSWER_RECIPES = {
    "monodepth2_noise_aug": {"augment": "noise"},
    "monodepth2_blur_aug": {"augment": "blur"},
    # one PGD step from a random start (Wong et al. 2020's fast adversarial training): twice plain training's cost,
    # where 2 steps would triple it on the CPU that trains the shipped weights
    "monodepth2_adv4": {"adversarial": 4.0, "adversarial_steps": 1},
}


def recipe_for(config: dict, preset: str) -> Recipe:
    """The recipe of a model config (see models/sfm.py) for a preset; a
    known-answer model's adds its robust training (KNOWN_ANSWER_RECIPES)."""
    recipe = _base_recipe(config, preset)
    robust = KNOWN_ANSWER_RECIPES.get(config.get("name"), {})
    return recipe.with_(augment=corruption_augment(robust["augment"]) if "augment" in robust else None,
                        adversarial=AdversarialTraining(robust["adversarial"], robust.get("adversarial_steps", 2))
                        if "adversarial" in robust else None)


def _base_recipe(config: dict, preset: str) -> Recipe:
    t_depth, t_pose = _is_transformer(config["depth"]), _is_transformer(config["pose"])
    pvt = "pvt" in (config["depth"].get("backbone"), config["pose"].get("backbone"))
    loss = LossConfig(upsample="nearest" if t_depth else "bilinear")
    if preset == "paper":
        opt = lambda t: Optim("adamw", 1e-5) if t else Optim("adam", 1e-4)  # noqa: E731
        return Recipe(
            preset="paper", size="paper", data="synthetic:192x640", batch_size=8 if pvt else 12,
            depth_optim=opt(t_depth), pose_optim=opt(t_pose), epochs=20, decay_at=15 / 20,
            jitter_p=1.0 if t_depth else 0.5, loss=loss, tie_break_noise=not t_depth, val_every=2000,
        )
    if preset == "demo":
        # From scratch in a few hundred steps: larger learning rates than the
        # papers' fine-tuning-from-ImageNet ones. Early on, a fast pose net
        # jumps to motions worse than "no motion" and the auto-mask then hides
        # most pixels (80% after 5 steps at 1e-3 vs 55% at 1e-4): a CNN pose
        # net recovers within ~100 steps and gains from 1e-3 overall (abs rel
        # 0.22 vs 0.29 at 2e-4), a transformer one stays stuck far longer, so
        # it gets 2e-4 (ct: 0.28 vs 0.31), and so does a CNN pose net with the
        # intrinsics head (monodepth2_k diverged to NaN at step 18 with 1e-3).
        # PVT pairs also need a warm-up (0.27 vs 0.37 without). Each scale is
        # scored at its own resolution (3x cheaper on a CPU).
        #
        # T,T pairs sat on an early plateau (700 steps gave tt_deit 0.29, 500
        # gave 0.31) until their pose net started at a small forward motion,
        # consistent with the depth net's initial ~0.2 m depths (tt_deit 0.28
        # in 500 steps). Learned-K models start from a generic camera
        # (principal point at the centre, fx = fy = 0.6 W, a ~80 degree
        # horizontal field of view) held for all but the last
        # DEMO_K_LEARN_STEPS: learning K from the first step let the focal
        # length collapse (to ~25% of the truth for the T,T pairs, abs rel
        # 0.40-0.45); with K held, a T,T pair still collapsed to constant depth
        # (disparity saturated at 1) without the forward-motion start, so
        # every learned-K model gets it too; a T,T pair that learns K still
        # needs 700 steps.
        learn_k = config["learn_intrinsics"]
        depth_lr = 1e-3 if t_depth else 5e-4
        pose_lr = 2e-4 if (t_pose or learn_k) else 1e-3
        steps = DEMO_STEPS_TT_K if (t_depth and t_pose and learn_k) else DEMO_STEPS
        opt = lambda t, lr: Optim("adamw", lr) if t else Optim("adam", lr)  # noqa: E731
        return Recipe(
            preset="demo", size="demo", data="synthetic", batch_size=4,
            depth_optim=opt(t_depth, depth_lr), pose_optim=opt(t_pose, pose_lr),
            steps=steps, decay_at=0.8, warmup_steps=100 if pvt else 0,
            jitter_p=1.0 if t_depth else 0.5, loss=replace(loss, scales_at="native"), tie_break_noise=not t_depth,
            val_every=250, val_limit=60, save_every=250,
            pose_init_forward=DEMO_FORWARD_PRIOR if (learn_k or (t_depth and t_pose)) else None,
            k_init_focal=DEMO_FOCAL_PRIOR if learn_k else None,
            k_learn_steps=DEMO_K_LEARN_STEPS if learn_k else None,
        )
    raise InputError(f"preset: expected 'demo' or 'paper', got {preset!r}")


PRESETS = ("demo", "paper")
