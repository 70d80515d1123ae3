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


def test_corrupted_images_are_the_library_s_bytes_on_the_unit_scale(batch):
    """Each target corrupted with its own draw, at the card's severity, as [0, 1] floats."""
    p = Perturbation("corruption", "shot_noise", 2.0)
    out = corrupt_images(batch, p, 7)
    from robustbench_sfm.measure.inputs import sample_rng

    for s, got in zip(batch.samples, out, strict=True):
        want = corruptions.corrupt(s.image_uint8(), "shot_noise", 2, rng=sample_rng(7, s.id, p))
        assert torch.equal(got, torch.from_numpy(want).permute(2, 0, 1).float() / 255.0)


def test_a_neighbour_is_corrupted_with_a_draw_of_its_own(batch):
    """The neighbour K is predicted from: corrupted like the target, drawn from (target id, offset)."""
    from robustbench_sfm.measure.inputs import sample_rng

    p = Perturbation("corruption", "gaussian_noise", 2.0)
    out = corrupt_images(batch, p, 3, offset=1)
    for s, got in zip(batch.samples, out, strict=True):
        want = corruptions.corrupt(s.image_uint8(s.context[1]), "gaussian_noise", 2, rng=sample_rng(3, f"{s.id}@+1", p))
        assert torch.equal(got, torch.from_numpy(want).permute(2, 0, 1).float() / 255.0)
    assert not torch.equal(out, corrupt_images(batch, p, 3))  # not the target's image, nor its draw


def test_load_batch_groups_samples_by_the_neighbours_they_have():
    """The first frame of a sequence has no previous frame: it goes into a batch of its own."""
    odom = open_dataset("synthetic", "odom", size=(96, 320))
    batches = load_batch(odom, [0, 1, 2], (96, 320))
    assert [b.offsets for b in batches] == [(1,), (-1, 1)] and [len(b.samples) for b in batches] == [1, 2]
    for b in batches:
        assert torch.equal(b.images, torch.stack([s.image for s in b.samples]))


def test_card_inputs_per_kind(batch):
    """What a card's model reads: the clean batch, or its corruption; and for a
    model that predicts K, the +1 neighbour (corrupted by a corruption card, clean otherwise)."""
    from robustbench_sfm.measure.inputs import card_inputs, k_source_offset

    assert k_source_offset(batch) == 1
    p = Perturbation("corruption", "gaussian_noise", 4.0)  # random: the seed must reach it
    clean = card_inputs(batch, Perturbation("clean", "clean"), 0, with_source=True)
    assert clean["x"] is batch.images
    assert torch.equal(clean["source"], torch.stack([s.context[1] for s in batch.samples]))
    corrupted = card_inputs(batch, p, 5, with_source=True)
    assert torch.equal(corrupted["x"], corrupt_images(batch, p, 5))
    assert torch.equal(corrupted["source"], corrupt_images(batch, p, 5, offset=1))
    attack = card_inputs(batch, Perturbation("attack", "pgd", 4.0), 0, with_source=False)
    assert attack["x"] is batch.images and attack["source"] is None


def test_uniform_noise_stays_in_the_eps_ball_and_is_seeded(batch):
    from robustbench_sfm.measure.inputs import uniform_noise

    x = batch.images
    a = uniform_noise(x, 4.0, torch.Generator().manual_seed(1))
    b = uniform_noise(x, 4.0, torch.Generator().manual_seed(1))
    c = uniform_noise(x, 4.0, torch.Generator().manual_seed(2))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert float((a - x).abs().max()) <= 4.0 / 255 + 1e-7 and float(a.min()) >= 0 and float(a.max()) <= 1
    assert float((a - x).abs().max()) > 3.99 / 255  # it uses the whole ball, not a smaller one
    import attacks

    u = torch.rand(x.shape, generator=torch.Generator().manual_seed(1), dtype=x.dtype)
    assert torch.equal(a, attacks.project(x + (2 * u - 1) * (4.0 / 255), x, 4.0 / 255))  # U(-eps, eps), projected
