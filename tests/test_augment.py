"""Colour jitter of the training inputs: the hue rotation is the HSV one,
every frame of a sample gets the same draw, and p=0 leaves images alone."""
import colorsys

import torch

from robustbench_sfm.training.augment import _shift_hue, color_jitter


def test_hue_shift_matches_colorsys():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 4, 5, generator=g)
    shift = torch.tensor([0.1, -0.3])
    out = _shift_hue(x, shift)
    for b in range(2):
        for i in range(4):
            for j in range(5):
                h, s, v = colorsys.rgb_to_hsv(*x[b, :, i, j].tolist())
                ref = colorsys.hsv_to_rgb((h + float(shift[b])) % 1.0, s, v)
                assert torch.allclose(out[b, :, i, j], torch.tensor(ref), atol=1e-5)


def test_one_draw_per_sample_shared_by_its_frames():
    g = torch.Generator().manual_seed(1)
    frame = torch.rand(3, 3, 8, 8, generator=g)
    a, b = color_jitter([frame, frame.clone()], torch.Generator().manual_seed(2), p=1.0)
    assert torch.equal(a, b) and not torch.allclose(a, frame)
    assert a.min() >= 0 and a.max() <= 1
    same = color_jitter([frame], torch.Generator().manual_seed(2), p=0.0)[0]
    assert torch.equal(same, frame)
