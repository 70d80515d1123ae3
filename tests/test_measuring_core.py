"""Claims of the measuring core checked against independent facts: SSIM
against scikit-image, the corruption seed, and resizing before corrupting."""
import numpy as np
import pytest
import torch

import corruptions
from robustbench_sfm.data.sample import resize_image
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.losses import ssim
from robustbench_sfm.measure.inputs import corrupt_images, load_batch
from robustbench_sfm.suites import Perturbation

RANDOM = ("gaussian_noise", "shot_noise", "impulse_noise", "glass_blur", "motion_blur", "snow", "frost", "fog",
          "elastic_transform")


def test_ssim_matches_scikit_image_inside_the_border():
    from skimage.metrics import structural_similarity

    rng = np.random.default_rng(0)
    x = rng.random((24, 32)).astype(np.float64)
    y = np.clip(x + 0.2 * rng.standard_normal((24, 32)), 0, 1)
    _, ref = structural_similarity(x, y, win_size=3, data_range=1.0, gaussian_weights=False,
                                   use_sample_covariance=False, full=True)
    ours = ssim(torch.tensor(x)[None, None], torch.tensor(y)[None, None])[0, 0].numpy()
    # ours is the loss clamp((1 - SSIM) / 2, 0, 1); borders differ only by the padding rule
    assert np.allclose(ours[1:-1, 1:-1], np.clip((1 - ref[1:-1, 1:-1]) / 2, 0, 1), atol=1e-6)


@pytest.fixture(scope="module")
def batch():
    ds = open_dataset("synthetic", "test", size=(96, 320))
    return load_batch(ds, [0, 1], (96, 320))[0]


def test_seed_changes_every_random_corruption_and_reproduces_it(batch):
    for name in RANDOM:
        p = Perturbation("corruption", name, 3.0)
        a, again, other = (corrupt_images(batch, p, seed, 0) for seed in (0, 0, 1))
        assert torch.equal(a, again), name
        assert not torch.equal(a, other), name


def test_images_are_resized_before_they_are_corrupted():
    big = open_dataset("synthetic:192x640", "test")
    (b,) = load_batch(big, [0], (96, 320))  # the runner's path: resized at load time
    p = Perturbation("corruption", "gaussian_noise", 5.0)
    scored = corrupt_images(b, p, 0, 0)[0]
    from robustbench_sfm.measure.inputs import sample_rng

    sample = big[0]
    resized_first = corruptions.corrupt(b.samples[0].image_uint8(resize_image(sample.image, (96, 320))),
                                        "gaussian_noise", 5, rng=sample_rng(0, sample.id, p))
    assert np.array_equal((scored.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8), resized_first)
    corrupted_first = corruptions.corrupt(sample.image_uint8(), "gaussian_noise", 5, rng=sample_rng(0, sample.id, p))
    after = resize_image(torch.from_numpy(corrupted_first).permute(2, 0, 1).float() / 255, (96, 320))
    assert not torch.allclose(after, scored, atol=2 / 255)  # the other order gives other bytes
