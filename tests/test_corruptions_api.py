"""corruptions API: shapes, reproducibility, no global state, batch, bad input."""
import subprocess
import sys

import numpy as np
import pytest

import corruptions
from corruptions import NAMES, RANDOM, corrupt, corrupt_batch


def image(h=64, w=96, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_names_are_imagecorruptions_order():
    assert NAMES == (
        "gaussian_noise", "shot_noise", "impulse_noise", "defocus_blur", "glass_blur", "motion_blur",
        "zoom_blur", "snow", "frost", "fog", "brightness", "contrast", "elastic_transform", "pixelate",
        "jpeg_compression",
    )
    assert sum(len(g) for g in corruptions.GROUPS.values()) == 15


@pytest.mark.parametrize("shape", [(192, 640), (384, 640), (33, 517), (101, 57)])
def test_every_corruption_keeps_shape_and_dtype(shape):
    img = image(*shape)
    for name in NAMES:
        out = corrupt(img, name, 5, 1)
        assert out.shape == img.shape and out.dtype == np.uint8, name


def test_same_seed_same_bytes_and_no_global_state():
    img = image()
    state = np.random.get_state()
    for name in NAMES:
        a = corrupt(img, name, 3, 1234)
        np.random.seed(999)  # global state must not matter
        b = corrupt(img, name, 3, np.random.default_rng(1234))
        assert a.tobytes() == b.tobytes(), name
        if name in RANDOM:
            assert corrupt(img, name, 3, 1235).tobytes() != a.tobytes(), f"{name} ignores its seed"
    np.random.set_state(state)
    np.random.seed(5)
    before = np.random.get_state()[1].copy()
    for name in NAMES:
        corrupt(img, name, 5, 0)
    assert np.array_equal(np.random.get_state()[1], before), "a corruption touched the global RNG"


def test_input_is_not_modified():
    img = image()
    keep = img.copy()
    for name in NAMES:
        corrupt(img, name, 5, 0)
    assert np.array_equal(img, keep)


def test_severity_increases_the_change():
    img = image(96, 160)
    for name in ("gaussian_noise", "defocus_blur", "contrast", "pixelate"):
        changes = [np.abs(corrupt(img, name, s, 0).astype(int) - img).mean() for s in (1, 3, 5)]
        assert changes[0] < changes[1] < changes[2], name


def test_batch_results_do_not_depend_on_workers():
    imgs = np.stack([image(48, 64, s) for s in range(5)])
    serial = corrupt_batch(imgs, "gaussian_noise", 5, seed=7, processes=0)
    parallel = corrupt_batch(imgs, "gaussian_noise", 5, seed=7, processes=2)
    assert serial.shape == imgs.shape
    assert np.array_equal(serial, parallel)
    # image i is the same whichever batch it is in
    alone = corrupt(imgs[3], "gaussian_noise", 5, corruptions.image_rng(7, 3))
    assert np.array_equal(serial[3], alone)
    assert not np.array_equal(serial[0], serial[1])


def test_batch_with_explicit_rngs():
    imgs = [image(40, 40, s) for s in range(3)]
    out = corrupt_batch(imgs, "shot_noise", 2, rngs=[1, 2, 3])
    assert isinstance(out, list) and np.array_equal(out[1], corrupt(imgs[1], "shot_noise", 2, 2))
    with pytest.raises(ValueError, match="rngs"):
        corrupt_batch(imgs, "shot_noise", 2, rngs=[1])


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((64, 64, 3), np.float32), "image: expected dtype uint8"),
        (np.zeros((64, 64), np.uint8), "image: expected shape HxWx3"),
        (np.zeros((64, 64, 4), np.uint8), "image: expected shape HxWx3"),
        (np.zeros((0, 64, 3), np.uint8), "image: empty"),
        (np.zeros((16, 64, 3), np.uint8), "at least 32 pixels"),
        ([[1, 2, 3]], "image: expected a numpy.ndarray"),
    ],
)
def test_bad_images(bad, match):
    with pytest.raises(ValueError, match=match):
        corrupt(bad, "fog", 5)


def test_bad_name_severity_rng():
    img = image()
    with pytest.raises(ValueError,
                       match="name: unknown corruption 'fogg'. Did you mean 'fog'.*Allowed: gaussian_noise"):
        corrupt(img, "fogg", 5)
    for sev in (0, 6, 2.5, "5", True):
        with pytest.raises(ValueError, match="severity: expected an integer in 1..5"):
            corrupt(img, "fog", sev)
    with pytest.raises(ValueError, match="rng"):
        corrupt(img, "fog", 5, rng="seed")


def test_missing_frost_textures_name_the_dependency(monkeypatch):
    import importlib.metadata

    from corruptions import textures

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    textures.frost_texture.cache_clear()
    textures.frost_rescaled.cache_clear()
    monkeypatch.setattr(textures.importlib.metadata, "distribution", missing)
    with pytest.raises(ImportError, match="imagecorruptions.*pip install --no-deps imagecorruptions==1.1.2"):
        corrupt(image(), "frost", 5)
    monkeypatch.undo()
    textures.frost_texture.cache_clear()
    textures.frost_rescaled.cache_clear()
    assert corrupt(image(), "frost", 5).shape == (64, 96, 3)


def test_library_never_imports_imagecorruptions():
    code = (
        "import sys, numpy as np\n"
        "from corruptions import NAMES, corrupt\n"
        "img = np.random.default_rng(0).integers(0, 256, (40, 48, 3), dtype=np.uint8)\n"
        "[corrupt(img, n, 5, 0) for n in NAMES]\n"
        "assert 'imagecorruptions' not in sys.modules, 'imported imagecorruptions'\n"
        "assert 'robustbench_sfm' not in sys.modules, 'corruptions must not depend on the harness'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
