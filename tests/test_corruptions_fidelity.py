"""Fidelity of `corruptions` against bethgelab imagecorruptions 1.1.2.

The reference runs through the compat shim in reference_imagecorruptions.py.
Tolerance everywhere: at most 1 grey level of difference on >= 99.9 % of the
values (float rounding can move a value across an integer boundary before the
final truncation to uint8).

Random corruptions: the reference draws from NumPy's global generator, so we
seed it and give our implementation a RandomState seeded identically; both
then consume the same draws in the same order and must agree to the same
tolerance. impulse_noise is the exception (see its tests).
"""
import functools

import cv2
import numpy as np
import pytest
import reference_imagecorruptions as reference
from skimage import data

from corruptions import NAMES, RANDOM, corrupt

IC_RANDOM = RANDOM & set(NAMES)  # the 15's random ones (RoboDepth's extras are not imagecorruptions')
DETERMINISTIC = [n for n in NAMES if n not in RANDOM]
GLOBAL_RNG = sorted(IC_RANDOM - {"impulse_noise"})


@pytest.fixture(scope="module")
def ic():
    try:
        return reference.load()
    except ImportError as exc:  # the README test command installs it
        pytest.fail(f"imagecorruptions (the fidelity reference) is not installed: {exc}")


@functools.cache
def photo(w, h, which="astronaut"):
    img = getattr(data, which)()
    return np.ascontiguousarray(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))


SIZES = {
    "kitti": (640, 192),
    "ddad": (640, 384),
    "odd": (333, 97),
}


def assert_close(ours, ref, what):
    assert ours.shape == ref.shape and ours.dtype == np.uint8 == ref.dtype, what
    diff = np.abs(ours.astype(np.int16) - ref.astype(np.int16))
    within = np.mean(diff <= 1)
    assert within >= 0.999, f"{what}: only {within:.5f} of values within 1 grey level (max diff {diff.max()})"


def reference_output(ic, image, name, severity, seed):
    np.random.seed(seed)
    return reference.corrupt(image, name, severity)


@pytest.mark.parametrize("size", list(SIZES))
@pytest.mark.parametrize("name", DETERMINISTIC)
def test_deterministic_corruptions_match_reference(ic, name, size):
    image = photo(*SIZES[size], "coffee" if size == "ddad" else "astronaut")
    for severity in (1, 2, 3, 4, 5):
        ref = reference_output(ic, image, name, severity, 0)
        assert_close(corrupt(image, name, severity), ref, f"{name}@{severity} {size}")


@pytest.mark.parametrize("name", [n for n in GLOBAL_RNG if n != "glass_blur"])
def test_random_corruptions_match_reference_given_the_same_draws(ic, name):
    for size, severities in (("kitti", (1, 3, 5)), ("odd", (2, 4, 5))):
        image = photo(*SIZES[size])
        for severity in severities:
            seed = 100 + severity
            ref = reference_output(ic, image, name, severity, seed)
            ours = corrupt(image, name, severity, np.random.RandomState(seed))
            assert_close(ours, ref, f"{name}@{severity} {size}")


def test_glass_blur_matches_reference_given_the_same_draws(ic):
    # the reference's per-pixel loop takes seconds at 640x192: small images here
    for (w, h) in ((96, 48), (77, 100)):
        image = photo(w, h)
        for severity in (1, 2, 3, 4, 5):
            ref = reference_output(ic, image, "glass_blur", severity, severity)
            ours = corrupt(image, "glass_blur", severity, np.random.RandomState(severity))
            assert_close(ours, ref, f"glass_blur@{severity} {w}x{h}")


def test_plasma_fractal_is_bit_identical(ic):
    from corruptions.weather import plasma_fractal

    for mapsize, decay in ((1024, 1.4), (256, 2.0), (2, 1.5)):
        np.random.seed(7)
        ref = ic.corruptions.plasma_fractal(mapsize, decay)
        assert np.array_equal(plasma_fractal(mapsize, decay, np.random.RandomState(7)), ref)


# ---------------------------------------------------------------- impulse noise
def test_impulse_noise_exact_when_the_reference_gets_a_seeded_generator(ic, monkeypatch):
    """The reference calls skimage's random_noise without an rng, so skimage
    draws from fresh OS entropy: no seed can reproduce it. Handing the same
    seeded Generator to its random_noise call shows the algorithm is the same
    (same Bernoulli fields, same draw order)."""
    import skimage.util

    original = skimage.util.random_noise
    image = photo(*SIZES["kitti"])
    for severity in (1, 5):
        seed = 40 + severity
        monkeypatch.setattr(
            ic.corruptions.sk.util, "random_noise",
            lambda img, seed=seed, **kw: original(img, rng=np.random.default_rng(seed), **kw),
        )
        ref = reference.corrupt(image, "impulse_noise", severity)
        assert_close(corrupt(image, "impulse_noise", severity, np.random.default_rng(seed)), ref, f"impulse@{severity}")


def test_impulse_noise_statistics_match_untouched_reference(ic):
    """Untouched reference (OS entropy) vs ours over several seeds: the share of
    values forced to 0 and to 255 and the per-channel histograms agree."""
    image = photo(*SIZES["kitti"])
    amount = 0.27
    # a value ends at 0 if flipped to pepper, or if it was 0 and not flipped
    expect0 = amount / 2 + (1 - amount) * np.mean(image == 0)
    expect255 = amount / 2 + (1 - amount) * np.mean(image == 255)
    for seed in range(3):
        ours = corrupt(image, "impulse_noise", 5, seed)
        ref = reference.corrupt(image, "impulse_noise", 5)
        for out in (ours, ref):
            # 368,640 Bernoulli draws: one standard deviation is ~0.0006
            assert abs(np.mean(out == 0) - expect0) < 0.003
            assert abs(np.mean(out == 255) - expect255) < 0.003
        for ch in range(3):
            # 16-bin histograms: sampling noise of their total-variation distance is ~0.004
            h1 = np.bincount(ours[..., ch].ravel() // 16, minlength=16) / ours[..., ch].size
            h2 = np.bincount(ref[..., ch].ravel() // 16, minlength=16) / ref[..., ch].size
            assert 0.5 * np.abs(h1 - h2).sum() < 0.012


# ---------------------------------------------------------------- the Generator path
@pytest.mark.parametrize("name", sorted(IC_RANDOM))
def test_generator_draws_give_reference_statistics(ic, name):
    """Production runs use numpy Generators, whose streams differ from the
    global RandomState, so outputs can only agree in distribution: the mean
    absolute change from the clean image, averaged over seeds, agrees with the
    reference's within 15 % (or 1 grey level)."""
    w, h = (96, 64) if name == "glass_blur" else SIZES["kitti"]
    image = photo(w, h)
    ours = np.mean([np.abs(corrupt(image, name, 5, s).astype(float) - image).mean() for s in range(4)])
    refs = []
    for s in range(4):
        np.random.seed(s)
        refs.append(np.abs(reference.corrupt(image, name, 5).astype(float) - image).mean())
    ref = np.mean(refs)
    assert abs(ours - ref) <= max(1.0, 0.15 * ref), f"{name}: mean |change| {ours:.2f} vs reference {ref:.2f}"
