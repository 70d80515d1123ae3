"""MT-SfMLearner networks (NeurAI-Lab/MT-SfMLearner): transformer depth and
pose networks with the `.ckpt` state-dict layout (model.depth_net.* /
model.pose_net.*; docs/PROTOCOLS.md §2)."""
from __future__ import annotations

import torch
from torch import nn

from .. import geometry
from .dpt import DPTDecoder, depth_reassembles, pose_reassembles
from .monodepth2 import PoseDecoder
from .pvt import PyramidVisionTransformerV2
from .vit import VisionTransformer

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def vit_hooks(depth: int) -> tuple[int, ...]:
    """Blocks whose outputs feed the decoder: [2, 5, 8, 11] for 12 blocks."""
    return tuple(depth * k // 4 - 1 for k in (1, 2, 3, 4))


class TransformerEncoder(nn.Module):
    """`img_mean` / `img_std` buffers (ImageNet statistics, repeated for 6
    channels), the backbone as `encoder`, and for DeiT the `reassemble` modules.

    backbone 'deit': ViT features at the hooked blocks; 'pvt': the four stages."""

    def __init__(self, backbone: str, in_images: int, img_size, vit: dict | None = None, pvt: dict | None = None,
                 reassemble: str = "depth", reassemble_channels=(96, 768, 1536, 3072)):
        super().__init__()
        self.backbone = backbone
        self.register_buffer("img_mean", torch.tensor(IMAGENET_MEAN * in_images).view(1, 3 * in_images, 1, 1))
        self.register_buffer("img_std", torch.tensor(IMAGENET_STD * in_images).view(1, 3 * in_images, 1, 1))
        if backbone == "deit":
            vit = dict(vit or {})
            self.encoder = VisionTransformer(img_size=img_size, in_chans=3 * in_images, **vit)
            dim = self.encoder.embed_dim
            self.hooks = vit_hooks(len(self.encoder.blocks))
            self.reassemble = depth_reassembles(dim, reassemble_channels) if reassemble == "depth" \
                else pose_reassembles(dim, reassemble_channels)
            self.num_ch_enc = list(reassemble_channels)
        elif backbone == "pvt":
            self.encoder = PyramidVisionTransformerV2(in_chans=3 * in_images, **(pvt or {"variant": "b4"}))
            self.num_ch_enc = list(self.encoder.embed_dims)
        else:
            raise ValueError(f"backbone must be 'deit' or 'pvt', got {backbone!r}")

    def forward(self, x):
        x = (x - self.img_mean) / self.img_std
        if self.backbone == "pvt":
            return self.encoder.features(x)
        p = self.encoder.patch_size
        grid = (x.shape[-2] // p, x.shape[-1] // p)
        if len(self.reassemble) == 4:  # depth: hooked blocks
            tokens = self.encoder.forward_hooks(x, self.hooks)
            return [r(t, grid) for r, t in zip(self.reassemble, tokens, strict=True)]
        # pose: the original computes all five maps from the final tokens, but
        # only the last feeds the decoder; the others are skipped (same result)
        return [self.reassemble[-1](self.encoder(x), grid)]


class MTDepthNet(nn.Module):
    """`encoder` (TransformerEncoder) + `decoder` (DPTDecoder) -> sigmoid disparities [s0..s3]."""

    def __init__(self, backbone: str = "deit", img_size=(192, 640), vit: dict | None = None, pvt: dict | None = None,
                 reassemble_channels=(96, 768, 1536, 3072), features: int = 96, head_channels: int = 32):
        super().__init__()
        self.encoder = TransformerEncoder(backbone, 1, img_size, vit, pvt, "depth", reassemble_channels)
        self.decoder = DPTDecoder(self.encoder.num_ch_enc, features, head_channels)

    def forward(self, images):
        return self.decoder(self.encoder(images))


class MTPoseNet(nn.Module):
    """`encoder` on [I_target, I_ref] (6 channels) + `decoder` (PoseDecoder,
    keys decoder.net.*). The decoder's 6 channels of frame 0 are split as in
    Monodepth2, rotation first (channels 0-2, Euler angles despite the
    original's name "axisangle") then translation (3-5); MT-SfMLearner then
    builds the pose vector [t, r] for pose_vec2mat (R = Rx Ry Rz), and the
    matrix maps target points into the reference frame (docs/PROTOCOLS.md §2.7).

    pose_order 'target_first' (MT-SfMLearner, and every released checkpoint):
    the target goes first for both neighbours, no inversion. 'temporal' (the
    CPU demo models): frames go in temporal order and the result is inverted
    for a previous frame, as in Monodepth2; the network's meaning is the same
    (T_B<-A for [A, B]), it only ever sees forward motion, which a transformer
    trained from scratch learns in minutes while the direction-agnostic task
    takes it far longer."""

    rotation_channels, translation_channels = slice(0, 3), slice(3, 6)  # of the decoder's raw output

    def __init__(self, backbone: str = "deit", img_size=(192, 640), vit: dict | None = None, pvt: dict | None = None,
                 reassemble_channels=(64, 256, 512, 1024, 2048), learn_intrinsics: bool = False,
                 pose_order: str = "target_first"):
        super().__init__()
        if pose_order not in ("target_first", "temporal"):
            raise ValueError(f"pose_order must be 'target_first' or 'temporal', got {pose_order!r}")
        self.pose_order = pose_order
        self.encoder = TransformerEncoder(backbone, 2, img_size, vit, pvt, "pose", reassemble_channels)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc[-1], 1, 2, learn_intrinsics)

    def _predict(self, first, second):
        out, focal, offset_k = self.decoder([self.encoder(torch.cat([first, second], 1))[-1]])
        raw = out[:, 0, 0]
        vec = torch.cat([raw[:, self.translation_channels], raw[:, self.rotation_channels]], 1)  # [t, r]
        return geometry.pose_vec2mat(vec), focal, offset_k

    def forward(self, target, source, offset: int = 1):
        if self.pose_order == "temporal" and offset < 0:
            T, focal, offset_k = self._predict(source, target)
            T = torch.linalg.inv(T)  # the network gave T_target<-source
        else:
            T, focal, offset_k = self._predict(target, source)
        result = {"T": T}
        if focal is not None:
            h, w = target.shape[-2:]
            result["K"] = geometry.intrinsics_from_predictions(focal, offset_k, h, w)
        return result
