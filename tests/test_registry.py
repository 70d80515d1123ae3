"""Registry: decorator, entry points through real packaging metadata, module:factory."""
import sys
import textwrap

import pytest
import torch
from conftest import run_cli

import robustbench_sfm as rb
from robustbench_sfm import registry
from robustbench_sfm.errors import InputError

PLUGIN_SRC = textwrap.dedent(
    """
    import torch
    from robustbench_sfm import ModelAdapter

    class ConstantDepth(ModelAdapter):
        name = "plugin_const"
        input_size = (32, 96)
        def __init__(self, value=7.0):
            self.value = value
        def depth(self, images):
            return torch.full_like(images[:, :1], self.value)

    def factory(checkpoint=None, **kw):
        return ConstantDepth(**kw)
    """
)


def _write_plugin(root, dist="rbsfm_test_plugin", module="rbsfm_test_plugin_mod", ep_name="plugin_const"):
    (root / f"{module}.py").write_text(PLUGIN_SRC)
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[robustbench_sfm.models]\n{ep_name} = {module}:factory\n")
    return module


@pytest.fixture
def clean_registry():
    registry._discover()  # the snapshot holds the zoo, whichever test ran first
    before = dict(registry._REGISTRY), dict(registry._ALIASES)
    yield
    registry._REGISTRY.clear(); registry._REGISTRY.update(before[0])
    registry._ALIASES.clear(); registry._ALIASES.update(before[1])


def test_register_decorator_and_create(clean_registry):
    @rb.register_model(aliases=("tiny_alias",))
    def tiny_test_model(checkpoint=None, scale=2.0):
        """A constant-depth test model."""
        return rb.CallableAdapter(lambda x: torch.full_like(x[:, :1], scale), input_size=(8, 8))

    assert "tiny_test_model" in rb.list_models()
    m = rb.create_model("tiny_alias", scale=3.0)
    assert m.name == "tiny_test_model"
    assert m.capabilities == {"depth"}
    assert float(m.depth(torch.zeros(1, 3, 8, 8)).mean()) == 3.0
    with pytest.raises(ValueError, match="already registered"):
        rb.register_model(tiny_test_model, name="tiny_test_model")


def test_capabilities_follow_overridden_methods():
    class WithPose(rb.ModelAdapter):
        def depth(self, images):
            return images[:, :1]

        def pose(self, target, source):
            return torch.eye(4).expand(target.shape[0], 4, 4)

    assert WithPose().capabilities == {"depth", "pose"}
    with pytest.raises(NotImplementedError):
        WithPose().intrinsics(None, None)


def test_duck_typed_object_is_wrapped():
    class Bare:
        input_size = (4, 4)

        def depth(self, images):
            return images[:, :1] + 1

    a = rb.as_adapter(Bare())
    assert isinstance(a, rb.ModelAdapter) and a.input_size == (4, 4)
    with pytest.raises(TypeError, match="depth"):
        rb.as_adapter(object())


def test_unknown_name_suggests(clean_registry):
    rb.register_model(lambda checkpoint=None: None, name="monodepth_like")
    with pytest.raises(InputError) as err:
        rb.create_model("monodepth_lik")
    assert "Did you mean 'monodepth_like'" in str(err.value)
    assert "Valid models:" in str(err.value)


def test_module_factory_path(tmp_path, monkeypatch, clean_registry):
    module = _write_plugin(tmp_path, dist="unused_dist", module="rbsfm_path_mod")
    monkeypatch.syspath_prepend(str(tmp_path))
    m = rb.create_model(f"{module}:factory", value=2.5)
    assert float(m.depth(torch.zeros(1, 3, 32, 96)).mean()) == 2.5
    with pytest.raises(InputError, match="no attribute"):
        rb.create_model(f"{module}:nope")
    with pytest.raises(InputError, match="cannot import"):
        rb.create_model("no_such_module_xyz:factory")


def test_entry_point_through_dist_info_metadata(tmp_path, monkeypatch, clean_registry):
    _write_plugin(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.refresh()
    assert "plugin_const" in rb.list_models()
    assert registry.get_spec("plugin_const").source == "entry-point"
    m = rb.create_model("plugin_const", value=4.0)
    assert m.input_size == (32, 96)
    assert float(m.depth(torch.zeros(2, 3, 32, 96)).mean()) == 4.0
    sys.modules.pop("rbsfm_test_plugin_mod", None)


def test_entry_point_is_listed_by_the_cli(tmp_path, rbsfm_env):
    _write_plugin(tmp_path)
    rbsfm_env["PYTHONPATH"] = f"{tmp_path}:{rbsfm_env['PYTHONPATH']}"
    out = run_cli(["models"], env=rbsfm_env)
    assert out.returncode == 0, out.stderr
    assert "plugin_const" in out.stdout


def test_broken_plugin_does_not_break_listing(tmp_path, monkeypatch, clean_registry):
    _write_plugin(tmp_path, dist="broken_dist", module="rbsfm_broken_mod", ep_name="broken_plugin")
    (tmp_path / "rbsfm_broken_mod.py").write_text("raise ImportError('boom')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.refresh()
    assert "broken_plugin" in rb.list_models()
    with pytest.raises(InputError, match="broken_plugin.*boom"):
        rb.create_model("broken_plugin")


def test_the_public_names_keep_their_import_paths():
    """The names the README and docs/ARCHITECTURE.md give users, where they say they are."""
    import robustbench_sfm as rb
    from robustbench_sfm import benchmark, create_model, register_model  # noqa: F401
    from robustbench_sfm.data import open_dataset  # noqa: F401
    from robustbench_sfm.harness import plan_run, run_plans  # noqa: F401
    from robustbench_sfm.metrics import depth_errors, kitti_odometry_errors  # noqa: F401
    from robustbench_sfm.options import ExecutionOptions, RunOptions  # noqa: F401
    from robustbench_sfm.results import load_cards  # noqa: F401

    assert rb.CallableAdapter is rb.adapter.CallableAdapter and callable(rb.list_models)
    assert {"model", "suite", "data", "checkpoint", "limit", "seed", "protocol"} <= set(rb.options.names(RunOptions))


def test_the_zoo_lists_its_parameter_counts_without_building_a_network():
    from robustbench_sfm.models.sfm import count_parameters
    from robustbench_sfm.models.zoo import PARAMS, SIZES, zoo_config

    for name, sizes in PARAMS.items():
        for size in SIZES:
            assert sizes[size] == count_parameters(zoo_config(name, size))["total"], (name, size)


def test_help_and_the_listings_never_import_torch():
    import subprocess
    import sys

    code = ("import sys\nfrom robustbench_sfm.cli import main\n"
            "for c in (['models'], ['suites'], ['datasets'], ['weights']):\n    main(c)\n"
            "for c in (['--help'], ['run', '--help'], ['report', '--help'], ['check', '--help']):\n"
            "    try:\n        main(c)\n    except SystemExit:\n        pass\n"
            "heavy = [m for m in ('torch', 'numpy', 'cv2', 'numba', 'pandas') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout


def test_every_bundled_name_is_registered_where_a_search_finds_it_and_no_two_modules_share_a_name():
    from collections import Counter
    from pathlib import Path

    from robustbench_sfm.registry import get_spec, list_models

    root = Path(__file__).resolve().parents[1]
    zoo = (root / "robustbench_sfm" / "models" / "zoo.py").read_text()
    field_zoo = (root / "robustbench_sfm" / "models" / "field_zoo.py").read_text()
    bundled = [n for n in list_models() if get_spec(n).source == "bundled" and get_spec(n).demo_weights]
    assert len(bundled) == 16  # six families and their _k twins, and the four models with known answers
    assert all(f'"{n}"' in zoo.split("ENTRIES = ")[1] for n in bundled), "a bundled model's name not written out"
    field = [n for n in list_models() if get_spec(n).source == "bundled" and not get_spec(n).demo_weights]
    assert "hr_depth" in field and all(get_spec(n).weights_required for n in field)  # the field's release models
    assert all(f'"{n}"' in field_zoo.split("FIELD_ENTRIES = ")[1] for n in field)
    names = Counter(p.name for d in ("robustbench_sfm", "corruptions", "attacks") for p in (root / d).rglob("*.py")
                    if p.name != "__init__.py")
    assert [n for n, k in names.items() if k > 1] == []
