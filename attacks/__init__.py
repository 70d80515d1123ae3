"""L-inf PGD (untargeted / targeted, with random restarts), APGD, a
gradient-free square-style search, universal perturbations, image-space patches and textures printed on rendered
surfaces, over any per-sample loss; flip targets, and attack sanity checks. Knows nothing of depth or datasets:
the harness hands it loss closures."""
from .apgd import APGDRecord, APGDResult, apgd, still_improving
from .flip import flip_horizontal, flip_target_loss, flip_vertical, rmse_per_sample
from .patches import PatchRecord, Placement, learn_patch, place, recoloured
from .pgd import PGDRecord, PGDResult, eval_mode, kurakin_iterations, pgd
from .rendered_patch import blurred, hue_rotated, mip, printed_on, sensor_noise
from .sanity import check_beats_random_noise, check_deterministic, check_nonzero_gradients
from .square import SquareRecord, SquareResult, square_search
from .starts import project, uniform_start
from .universal import UniversalRecord, apply_universal, learn_universal

__all__ = [
    "kurakin_iterations", "pgd", "PGDResult", "PGDRecord", "project", "uniform_start", "eval_mode",
    "apgd", "APGDResult", "APGDRecord", "still_improving", "square_search", "SquareResult", "SquareRecord",
    "flip_horizontal", "flip_vertical", "flip_target_loss", "rmse_per_sample",
    "check_nonzero_gradients", "check_deterministic", "check_beats_random_noise",
    "learn_universal", "apply_universal", "UniversalRecord",
    "place", "Placement", "recoloured", "learn_patch", "PatchRecord",
    "printed_on", "mip", "hue_rotated", "blurred", "sensor_noise",
]
