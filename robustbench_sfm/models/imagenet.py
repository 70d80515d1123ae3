"""Applying local ImageNet weights (``--pretrained PATH``) to the encoders.

Rules (docs/PROTOCOLS.md §1.1, §2.2, §2.6): the classifier of DeiT is dropped and
its 14x14 position grid is resized bicubically to the input grid (cls kept);
for a 6-channel pose input the RGB kernel of the first layer is repeated
twice along the input channels and divided by 2.
"""
from __future__ import annotations

import warnings

import torch
from torch import nn

from .checkpoints import CheckpointError, read_imagenet_weights
from .pvt import PyramidVisionTransformerV2
from .resnet import ResNet, adapt_input_conv
from .vit import VisionTransformer, resize_pos_embed

FIRST_CONV = {"resnet": "conv1.weight", "deit": "patch_embed.proj.weight", "pvt": "patch_embed1.proj.weight"}
BACKBONES = {"resnet": ResNet, "deit": VisionTransformer, "pvt": PyramidVisionTransformerV2}


def adapt_state(kind: str, state: dict, backbone: nn.Module) -> dict:
    """The ImageNet state dict made to fit ``backbone`` (first conv, pos grid, head)."""
    state = dict(state)
    first = FIRST_CONV[kind]
    own = backbone.state_dict()
    if first in state and first in own and state[first].shape[1] != own[first].shape[1]:
        state[first] = adapt_input_conv(state[first], own[first].shape[1])
    if kind == "deit":
        distilled = "dist_token" in state
        for k in [k for k in state if k.startswith("head") or k == "dist_token"]:
            state.pop(k)
        pos = state["pos_embed"]
        if distilled:  # drop the distillation token's position, keep cls
            pos = torch.cat([pos[:, :1], pos[:, 2:]], dim=1)
        if pos.shape != own["pos_embed"].shape:
            pos = resize_pos_embed(pos, None, backbone.grid)
        state["pos_embed"] = pos
    return state


def load_imagenet(backbone: nn.Module, path: str) -> list[str]:
    """Load ImageNet weights into one backbone module; returns the keys of the
    backbone left at their initialisation (reported, not fatal: the classifier
    of ResNet/PVT is kept from the file, extra modules stay random)."""
    kind, state = read_imagenet_weights(path)
    if not isinstance(backbone, BACKBONES[kind]):
        raise CheckpointError(f"{path} holds {kind} weights, which do not fit a {type(backbone).__name__}")
    state = adapt_state(kind, state, backbone)
    own = backbone.state_dict()
    mismatched = [k for k in state if k in own and state[k].shape != own[k].shape]
    if mismatched:
        raise CheckpointError(
            f"{path}: ImageNet weights do not fit the backbone: "
            + "; ".join(f"{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}" for k in mismatched[:5])
        )
    result = backbone.load_state_dict(state, strict=True)
    if result.unexpected_keys:
        warnings.warn(f"{path}: ignored {len(result.unexpected_keys)} keys not in the backbone", stacklevel=2)
    return list(result.missing_keys)
