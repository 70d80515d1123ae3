"""bethgelab imagecorruptions 1.1.2, the fidelity reference, made importable on
a current stack by a small compat shim (used by tests and benchmarks only;
the library itself never imports imagecorruptions).

The shim changes no algorithm: it restores `np.float_` (NumPy 2 removed it;
fog's plasma fractal uses it), provides a `pkg_resources.resource_filename`
stand-in (frost textures; setuptools >= 82 dropped pkg_resources), and maps
skimage's removed `multichannel=True` keyword to `channel_axis=-1`.
"""
from __future__ import annotations

import importlib
import os
import sys
import types
import warnings


def load():
    """Import and return the patched `imagecorruptions` module, or raise
    ImportError if it is not installed."""
    import numpy as np

    if not hasattr(np, "float_"):
        np.float_ = np.float64
    stand_in = None
    if "pkg_resources" not in sys.modules:
        try:
            import pkg_resources  # noqa: F401
        except ImportError:
            # only while imagecorruptions imports (it binds resource_filename
            # then); a lasting fake pkg_resources would confuse other tools
            stand_in = types.ModuleType("pkg_resources")

            def resource_filename(package, path):
                mod = importlib.import_module(package)
                return os.path.join(os.path.dirname(mod.__file__), path)

            stand_in.resource_filename = resource_filename
            sys.modules["pkg_resources"] = stand_in
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            ic = importlib.import_module("imagecorruptions")
    finally:
        if stand_in is not None and sys.modules.get("pkg_resources") is stand_in:
            del sys.modules["pkg_resources"]
    mod = sys.modules["imagecorruptions.corruptions"]
    if not getattr(mod, "_rbsfm_shimmed", False):
        from skimage.filters import gaussian as _gaussian

        def gaussian(image, *args, multichannel=None, **kwargs):
            if multichannel:
                kwargs.setdefault("channel_axis", -1)
            return _gaussian(image, *args, **kwargs)

        mod.gaussian = gaussian
        mod._rbsfm_shimmed = True
    return ic


def corrupt(image, name, severity):
    """Reference corruption of a uint8 HxWx3 image (global NumPy RNG)."""
    ic = load()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ic.corrupt(image, corruption_name=name, severity=severity)
