"""Self-supervised training of the bundled models (`rbsfm train`) and the
cache of demo checkpoints that makes the embedded default real."""
from .recipes import PRESETS, Recipe, recipe_for
from .trainer import TrainResult, train

__all__ = ["PRESETS", "Recipe", "recipe_for", "TrainResult", "train"]
