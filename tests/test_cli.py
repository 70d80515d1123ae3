"""CLI spine: help for every verb, listings, exit codes, did-you-mean."""
import subprocess
import sys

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


def _subparsers():
    import argparse

    from robustbench_sfm.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, sub.choices


def test_every_subcommand_has_a_description_examples_that_parse_and_help_on_every_option():
    import shlex

    from robustbench_sfm.cli import EXAMPLES

    parser, commands = _subparsers()
    assert set(EXAMPLES) == set(commands)
    for name, p in commands.items():
        assert p.description and len(EXAMPLES[name]) >= 1, name
        assert "examples:" in p.format_help()
        for action in p._actions:
            if action.option_strings and action.dest not in ("help",):
                assert action.help, f"rbsfm {name} {action.option_strings[0]} has no help text"
        for line in EXAMPLES[name]:
            args = parser.parse_args(shlex.split(line)[1:])
            assert args.command == name, line


def test_run_help_shows_its_defaults_and_the_readme_tour_parses():
    import re
    import shlex

    from conftest import ROOT

    parser, commands = _subparsers()
    text = commands["run"].format_help()
    for flag, default in (("--suite", "clean"), ("--batch-size", "4"), ("--seed", "0"), ("--device", "cpu"),
                          ("--results", "./results")):
        block = text.split("options:", 1)[1].split(f"\n  {flag}", 1)[1].split("\n  --", 1)[0]
        assert f"default: {default}" in " ".join(block.split()), flag
    tour = (ROOT / "README.md").read_text().split("## A short tour", 1)[1].split("```bash\n", 1)[1].split("```")[0]
    lines = re.sub(r"\\\n\s*", " ", tour).splitlines()
    for line in lines:
        cmd = line.split("#")[0].strip()
        for part in cmd.split(" | "):
            if part.startswith("rbsfm "):
                parser.parse_args(shlex.split(part)[1:])


def test_run_ends_with_the_suites_aggregates_or_what_they_miss(tmp_path, capsys):
    from robustbench_sfm.cli import main

    results = str(tmp_path / "r")
    assert main(["run", "--model", "monodepth2", "--suite", "corruptions", "--limit", "6", "--results", results,
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "µRMSE natural " in out and "≈[" in out and "mRR-15" in out and "t_err" not in out
    assert main(["run", "--model", "monodepth2", "--suite", "pgd", "--eps", "1", "--limit", "6", "--results",
                 results, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "PGD AUC: incomplete, missing pgd@0.25" in out and "µRMSE natural" not in out


@pytest.mark.parametrize("args", [["run", "--model", "tt_deti"],
                                  ["run", "--model", "tt_deit", "--suite", "corruption"]])
def test_an_unknown_model_or_suite_is_refused_before_torch_is_imported(args, rbsfm_env):
    """A typo answers at once (benchmarks/bench_cli.py: about 0.1 s): nothing heavy is imported first."""
    code = (f"import sys\nfrom robustbench_sfm.cli import main\nrc = main({args!r})\n"
            "print('torch' in sys.modules, 'numpy' in sys.modules, rc)")
    out = subprocess.run([sys.executable, "-c", code], env=rbsfm_env, capture_output=True, text=True)
    assert out.stdout.split() == ["False", "False", "2"], (out.stdout, out.stderr)
    assert "Did you mean" in out.stderr or "Valid" in out.stderr


def test_listings_wrap_to_the_terminal_width_and_a_pipe_gets_whole_lines(rbsfm_env):
    wide = subprocess.run([sys.executable, "-m", "robustbench_sfm", "models"], env=rbsfm_env, capture_output=True,
                          text=True).stdout
    assert max(map(len, wide.splitlines())) > 100  # a pipe: one row per model, never cut
    for verb in ("models", "weights", "suites"):
        out = subprocess.run([sys.executable, "-m", "robustbench_sfm", verb], env={**rbsfm_env, "COLUMNS": "120"},
                             capture_output=True, text=True).stdout
        assert max(map(len, out.splitlines())) <= 120, verb
    narrow = subprocess.run([sys.executable, "-m", "robustbench_sfm", "models"], env={**rbsfm_env, "COLUMNS": "100"},
                            capture_output=True, text=True).stdout
    from collections import Counter

    def letters(text):  # every character but blanks and the rules' dashes (a line may break after a hyphen)
        return Counter("".join(text.split()).replace("-", ""))

    assert letters(narrow) == letters(wide)  # wrapped, nothing lost


def test_a_listing_piped_into_a_reader_that_leaves_ends_quietly(rbsfm_env):
    out = subprocess.run(f"{sys.executable} -m robustbench_sfm models | true", shell=True, env=rbsfm_env,
                         capture_output=True, text=True)  # the reader is gone before the first line is written
    assert "Traceback" not in out.stderr and "BrokenPipe" not in out.stderr, out.stderr
