"""CLI spine: help for every verb, listings, exit codes, did-you-mean."""
import pytest
from conftest import run_cli

from robustbench_sfm.cli import main
from robustbench_sfm.errors import InputError

VERBS = ["run", "report", "check", "train", "models", "suites", "datasets"]


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--help"])
    assert e.value.code == 0
    assert "usage: rbsfm " + verb in capsys.readouterr().out


def test_top_level_help_via_console_entry(rbsfm_env):
    out = run_cli(["--help"], env=rbsfm_env)
    assert out.returncode == 0
    for verb in VERBS:
        assert verb in out.stdout


def test_listings(capsys):
    assert main(["suites"]) == 0
    out = capsys.readouterr().out
    assert "corruptions" in out and "pgd" in out and "flip" in out
    assert main(["datasets"]) == 0
    out = capsys.readouterr().out
    for spec in ("synthetic", "kitti:/path", "kitti-odom:/path", "ddad:/path", "folder:/path"):
        assert spec in out


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run"])  # --model is required
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["frobnicate"])
    assert e.value.code == 2


def test_unknown_suite_and_dataset_suggest(capsys):
    assert main(["run", "--model", "no_such_model_zz", "--suite", "clean"]) == 2
    assert "unknown model" in capsys.readouterr().err
    from robustbench_sfm.data.spec import parse_spec
    from robustbench_sfm.errors import InputError
    from robustbench_sfm.suites import get_suite

    with pytest.raises(InputError, match="Did you mean 'corruptions'"):
        get_suite("corruption")
    with pytest.raises(InputError, match="Did you mean 'kitti'"):
        parse_spec("kiti:/data")
    with pytest.raises(InputError, match="does not exist"):
        parse_spec("kitti:/definitely/not/here")


def test_severities_and_eps_pick_levels_and_reject_bad_ones():
    from robustbench_sfm.suites import get_suite, with_levels

    full = with_levels(get_suite("corruptions"), "1-5")
    assert [p.label for p in full.perturbations] == [p.label for p in get_suite("corruptions-full").perturbations]
    assert [p.level for p in with_levels(get_suite("corruptions"), "1,3,5").perturbations[1:4]] == [1.0, 3.0, 5.0]
    assert [p.label for p in with_levels(get_suite("pgd"), eps="1,4").perturbations] == ["clean", "pgd@1", "pgd@4"]
    for bad, match in (("0", "not a severity"), ("6", "not a severity"), ("x", "cannot read")):
        with pytest.raises(InputError, match=match):
            with_levels(get_suite("corruptions"), bad)
    with pytest.raises(InputError, match="no attacks"):
        with_levels(get_suite("corruptions"), eps="4")


def test_run_rejects_a_bad_severity_before_any_compute(tmp_path, capsys):
    from robustbench_sfm.cli import main

    with pytest.raises(SystemExit) as exc:  # refused by the parser itself (options.py declares the range)
        main(["run", "--model", "monodepth2", "--suite", "corruptions", "--severities", "6",
              "--results", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "argument --severities: 6 is not a severity" in capsys.readouterr().err and not (tmp_path / "r").exists()
