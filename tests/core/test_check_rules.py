"""The CI gate's rules, in process: per-metric tolerances and directions at
their boundaries, every finding kind and its exit code, baseline validation
and the rendered verdict."""
import json

import pytest

from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.errors import InputError
from robustbench_sfm.reporting import gate as C


def card(model="m", level=None, metrics=None, sha="a" * 64, version="p:1;suite:1", weights="checkpoint",
         name=None, seed=0):
    kind = "clean" if level is None else "corruption"
    return cards.make_card(model={"name": model, "weights_sha256": sha, "weights": weights},
                       dataset={"name": "synthetic", "split": "test"},
                       perturbation={"kind": kind, "name": name or ("clean" if level is None else "fog"),
                                     "level": level},
                       protocol={"name": "p", "version": version}, seed=seed,
                       metrics=metrics or {"abs_rel": 0.5, "rmse": 4.0, "a1": 0.5}, n_images=4,
                       suite={"name": "s", "version": "1"})


def statuses(findings):
    return sorted((f.status, f.metric) for f in findings if f.status != "ok")


# ----------------------------------------------------------------- rules
def test_the_default_rule_of_each_metric_family():
    assert C.METRICS["abs_rel"] == C.METRICS["rmse_log"] == C.MetricRule("lower", "rel", 0.02)
    assert C.METRICS["a1"] == C.METRICS["a3"] == C.MetricRule("higher", "abs", 0.005)
    assert C.METRICS["t_err"] == C.METRICS["ate_std"] == C.MetricRule("lower", "rel", 0.05)
    assert C.METRICS["fx_err"] == C.MetricRule("closer_to_zero", "abs", 0.5)
    assert C.METRICS["cy_abs_err"] == C.MetricRule("lower", "abs", 0.5)
    assert C.METRICS["pgd_auc"] == C.METRICS["mu_rmse_flip_v"] == C.MetricRule("lower", "rel", 0.02)
    assert C.METRICS["t_err_natural"] == C.METRICS["t_err"]
    assert C.METRICS["mrr_15"] == C.MetricRule("higher", "abs", 0.5)
    assert C.METRICS["mce_15"] == C.MetricRule("lower", "abs", 0.5)


@pytest.mark.parametrize("rule, base, cur, expected", [
    (C.MetricRule("lower", "rel", 0.25), 4.0, 5.0, "ok"),  # exactly at the margin: ok
    (C.MetricRule("lower", "rel", 0.25), 4.0, 5.0001, "regression"),
    (C.MetricRule("lower", "rel", 0.25), 4.0, 3.0, "ok"),
    (C.MetricRule("lower", "rel", 0.25), 4.0, 2.9999, "improvement"),
    (C.MetricRule("lower", "rel", 0.25), -4.0, -2.9, "regression"),  # the margin is relative to |base|
    (C.MetricRule("higher", "abs", 0.25), 0.5, 0.25, "ok"),
    (C.MetricRule("higher", "abs", 0.25), 0.5, 0.2499, "regression"),
    (C.MetricRule("higher", "abs", 0.25), 0.5, 0.7501, "improvement"),
    (C.MetricRule("higher", "abs", 0.0), 0.5, 0.5, "ok"),
    (C.MetricRule("higher", "abs", 0.0), 0.5, 0.4999, "regression"),
    (C.MetricRule("closer_to_zero", "abs", 0.5), -2.0, 2.0, "ok"),  # the sign does not matter
    (C.MetricRule("closer_to_zero", "abs", 0.5), -2.0, -2.5001, "regression"),
    (C.MetricRule("closer_to_zero", "abs", 0.5), 2.0, -1.4999, "improvement"),
])
def test_verdict_at_the_boundaries(rule, base, cur, expected):
    assert C.verdict(rule, base, cur) == expected


def test_tolerance_specs():
    assert C.parse_tolerance(None) == {} and C.parse_tolerance("  ") == {}
    everything = C.parse_tolerance("0.1")
    assert set(everything) == set(C.METRICS) and set(everything.values()) == {0.1}
    assert C.parse_tolerance(" rmse=0.5, a1 = 0.25") == {"rmse": 0.5, "a1": 0.25}
    assert C.parse_tolerance("0") == {m: 0.0 for m in C.METRICS}
    for bad, message in (("-1", "finite number >= 0"), ("inf", "finite number >= 0"), ("rmse", "METRIC=VALUE"),
                         ("rmse=x", "not a number"), ("rmse=-1", "must be a finite number"),
                         ("rmse=nan", "must be a finite number"), ("rmsee=1", "Did you mean 'rmse'")):
        with pytest.raises(InputError, match=message):
            C.parse_tolerance(bad)


def test_command_line_tolerances_override_the_file_and_keep_the_direction():
    r = C.rules({"rmse": 0.1, "a1": 0.2}, {"rmse": 0.3})
    assert r["rmse"] == C.MetricRule("lower", "rel", 0.3) and r["a1"] == C.MetricRule("higher", "abs", 0.2)
    assert r["abs_rel"] == C.METRICS["abs_rel"] and C.METRICS["rmse"].tolerance == 0.02  # defaults untouched


def test_tolerances_scoped_to_a_perturbation_kind():
    spec = C.parse_tolerance("1e-5,attack:0.01,attack:a1=0.002")
    assert spec["rmse"] == 1e-5 and spec["attack:rmse"] == 0.01 and spec["attack:a1"] == 0.002
    r = C.rules({"rmse": 0.1, "corruption:rmse": 0.2}, {"attack:rmse": 0.3})
    assert r["rmse"].tolerance == 0.1 and r.for_kind("rmse", "clean").tolerance == 0.1
    assert r.for_kind("rmse", "corruption").tolerance == 0.2 and r.for_kind("rmse", "attack").tolerance == 0.3
    assert C.rules({"attack:rmse": 0.3}, {"rmse": 0.05}).for_kind("rmse", "attack").tolerance == 0.05  # CLI wins
    assert r.for_kind("a1", "attack") == C.METRICS["a1"]
    with pytest.raises(InputError, match="scope is one of"):
        C.parse_tolerance("atack:0.01")
    with pytest.raises(InputError, match="unknown metric"):
        C.check_tolerance_keys({"attack:rmsee": 1.0}, "b.json")


def test_a_scoped_tolerance_judges_only_its_kind_of_card():
    attack = cards.make_card(model={"name": "m", "weights_sha256": "a" * 64, "weights": "checkpoint"},
                         dataset={"name": "synthetic", "split": "test"},
                         perturbation={"kind": "attack", "name": "pgd", "level": 4.0},
                         protocol={"name": "p", "version": "p:1;suite:1"}, seed=0,
                         metrics={"abs_rel": 0.5, "rmse": 4.0, "a1": 0.5}, n_images=4)
    base = C.make_baseline([card(level=5.0), attack], {"rmse": 1e-4, "attack:rmse": 0.01})
    moved = [json.loads(json.dumps(c)) for c in (card(level=5.0), attack)]
    for c in moved:
        c["metrics"]["rmse"] *= 1.005  # +0.5 %: round-off for an attack card, a change for a corruption card
    found = {(f.what.split()[-1], f.status) for f in C.compare(base, moved) if f.metric == "rmse"}
    assert found == {("fog@5", "regression"), ("pgd@4", "ok")}
    # older baselines carry no kind: it is read off the perturbation's name
    for e in base["entries"]:
        e.pop("kind")
    assert {(f.what.split()[-1], f.status) for f in C.compare(base, moved) if f.metric == "rmse"} == found


def test_tolerance_errors_name_the_part_at_fault():
    with pytest.raises(InputError, match=r"--tolerance -1: must be"):
        C.parse_tolerance("-1")
    with pytest.raises(InputError, match=r"--tolerance rmse: must be"):
        C.parse_tolerance("rmse=-1")
    C.check_tolerance_keys({"attack:rmse": 0.01, "rmse": 0.1}, "b.json")  # scoped keys are known keys
    with pytest.raises(InputError, match="b.json: tolerance for unknown metric 'bogus:rmse'"):
        C.check_tolerance_keys({"bogus:rmse": 1.0}, "b.json")


def test_a_baseline_with_an_unknown_scoped_tolerance_names_its_file(tmp_path):
    b = C.make_baseline([card()], {"attack:rmse": 0.01})
    b["tolerances"]["attack:rmsee"] = 1.0
    C.write_baseline(tmp_path / "b.json", b)
    with pytest.raises(InputError, match=r"b\.json: tolerance for unknown metric 'attack:rmsee'"):
        C.read_baseline(tmp_path / "b.json")


def test_entries_carry_their_kind_and_the_card_kind_decides_the_scope():
    """A corruption the name table does not know (a plugin's, or a newer suite's)
    is still judged as a corruption: by the kind its card says."""
    custom = cards.make_card(model={"name": "m", "weights_sha256": "a" * 64, "weights": "checkpoint"},
                             dataset={"name": "synthetic", "split": "test"},
                             perturbation={"kind": "corruption", "name": "my_blur", "level": 5.0},
                             protocol={"name": "p", "version": "p:1;suite:1"}, seed=0,
                             metrics={"abs_rel": 0.5, "rmse": 4.0, "a1": 0.5}, n_images=4)
    base = C.make_baseline([custom], {"rmse": 1e-4, "attack:rmse": 0.01})
    assert base["entries"][0]["kind"] == "corruption"
    moved = json.loads(json.dumps(custom))
    moved["metrics"]["rmse"] *= 1.005
    assert [f.status for f in C.compare(base, [moved]) if f.metric == "rmse"] == ["regression"]


def flip_cards(scale=1.0):
    out = []
    for eps in (1.0, 2.0, 4.0):
        out.append(cards.make_card(model={"name": "m", "weights_sha256": "a" * 64, "weights": "checkpoint"},
                                   dataset={"name": "synthetic", "split": "test"},
                                   perturbation={"kind": "attack", "name": "flip_h", "level": eps},
                                   protocol={"name": "p", "version": "p:1;suite:1"}, seed=0,
                                   metrics={"rmse": (5.0 + eps) * scale}, n_images=4))
    return out


def test_an_attack_aggregate_is_judged_by_the_attack_tolerance():
    base = C.make_baseline(flip_cards(), C.parse_tolerance("0.0001,attack:0.01"))
    assert [a["aggregate"] for a in base["aggregates"]] == ["mu_rmse_flip_h"]
    found = {(f.metric, f.status) for f in C.compare(base, flip_cards(1.005)) if f.metric == "mu_rmse_flip_h"}
    assert found == {("mu_rmse_flip_h", "ok")}  # +0.5 %: within 1 % for attacks, not within 1e-4


def test_aggregates_are_matched_by_checkpoint_under_full_match():
    """Two checkpoints of one model in one baseline: each aggregate is
    compared with its own checkpoint's, not with the other's; a retrained
    checkpoint's cards the baseline does not know are new."""
    retrained = [json.loads(json.dumps(c)) for c in flip_cards(1.5)]
    for c in retrained:
        c["model"]["weights_sha256"] = "b" * 64
        c["key"] = cards.job_key(**cards.identity(c))
    base = C.make_baseline(flip_cards() + retrained)
    agg = [f for f in C.compare(base, flip_cards() + retrained) if f.metric == "mu_rmse_flip_h"]
    assert [f.status for f in agg] == ["ok", "ok"] and all(f.current == f.baseline for f in agg)
    found = C.compare(C.make_baseline(flip_cards()), flip_cards() + retrained)
    assert sum(f.status == "new" for f in found) == 3
    loose = [f for f in C.compare(C.make_baseline(flip_cards()), retrained, match="model")
             if f.metric == "mu_rmse_flip_h"]
    assert [f.status for f in loose] == ["regression"]  # --match model: the retrained run is judged by the old one


def test_the_card_index_finds_same_stale_and_changed_cards():
    e = C._entry(card(level=5.0))
    stale = C._entry(card(level=5.0, version="p:2;suite:1"))
    other = C._entry(card(level=5.0, sha="b" * 64))
    index = C.CardIndex([stale, other])
    assert index.same(e) == [] and index.other_versions(e) == [stale] and index.other_checkpoints(e) == [stale, other]
    empty = C.CardIndex([])
    assert empty.same(e) == empty.other_versions(e) == empty.other_checkpoints(e) == []
    assert C.CardIndex([other], "model").same(e) == [other]  # --match model: the checkpoint is not identity
    with pytest.raises(InputError, match="--match"):
        C.CardIndex([], "fuzzy")
    rule_of = C.rules({}, {})
    assert [f.status for f in C.match_entry(e, C.CardIndex([e]), rule_of)[0]] == ["ok"] * 3
    assert [f.status for f in C.match_entry(e, C.CardIndex([stale]), rule_of)[0]] == ["stale"]
    assert [f.status for f in C.match_entry(e, C.CardIndex([other]), rule_of)[0]] == ["checkpoint_changed"]
    assert [f.status for f in C.match_entry(e, C.CardIndex([]), rule_of)[0]] == ["missing"]
    worse = {**e, "metrics": {**e["metrics"], "rmse": 9.0}}
    assert {(f.metric, f.status) for f in C.compare_entry(e, worse, rule_of)} >= {("rmse", "regression")}


# ----------------------------------------------------------------- comparison
@pytest.fixture
def base_cards():
    return [card(), card(level=3.0, metrics={"abs_rel": 0.6, "rmse": 5.0, "a1": 0.4})]


def test_same_cards_pass_and_worse_ones_fail(base_cards):
    b = C.make_baseline(base_cards)
    f = C.compare(b, base_cards)
    assert statuses(f) == [] and C.exit_code(f) == C.EXIT_OK
    assert sum(x.status == "ok" for x in f) == 6 + len(b["aggregates"])
    worse = [card(metrics={"abs_rel": 0.5, "rmse": 4.2, "a1": 0.5}), base_cards[1]]
    f = C.compare(b, worse)
    assert ("regression", "rmse") in statuses(f) and C.exit_code(f) == C.EXIT_FAIL
    reg = next(x for x in f if x.status == "regression" and x.metric == "rmse" and "clean" in x.what)
    assert (reg.baseline, reg.current, reg.tolerance) == (4.0, 4.2, 0.02)
    assert C.compare(b, worse, tolerance="rmse=0.06") and C.exit_code(C.compare(b, worse, tolerance="rmse=0.06")) == 0
    better = [card(metrics={"abs_rel": 0.5, "rmse": 3.0, "a1": 0.5}), base_cards[1]]
    f = C.compare(b, better)
    assert ("improvement", "rmse") in statuses(f) and C.exit_code(f) == C.EXIT_OK


def test_missing_cards_and_metrics_fail(base_cards):
    b = C.make_baseline(base_cards)
    f = C.compare(b, base_cards[:1])
    missing = [x for x in f if x.status == "missing"]
    assert missing and missing[0].note == "no result card" and C.exit_code(f) == C.EXIT_FAIL
    f = C.compare(b, [card(metrics={"abs_rel": 0.5, "rmse": 4.0}), base_cards[1]])
    gone = [x for x in f if x.status == "missing" and x.metric == "a1"]
    assert gone and gone[0].note == "metric absent from the card" and gone[0].baseline == 0.5


def test_other_protocol_versions_are_stale_and_other_checkpoints_changed(base_cards):
    b = C.make_baseline(base_cards)
    f = C.compare(b, [card(version="p:2;suite:1"), card(level=3.0, version="p:2;suite:1")])
    assert {x.status for x in f} == {"stale"} and C.exit_code(f) == C.EXIT_STALE
    assert "baseline protocol p:1;suite:1, cards have p:2;suite:1" in f[0].note
    retrained = [card(sha="b" * 64), card(level=3.0, sha="b" * 64, metrics={"abs_rel": 0.6, "rmse": 5.0, "a1": 0.4})]
    f = C.compare(b, retrained)
    assert {x.status for x in f} == {"checkpoint_changed", "new"} and C.exit_code(f) == C.EXIT_FAIL
    assert [x.status for x in f].count("new") == 2  # the retrained cards have no entry of their own
    assert "aaaaaaaaaaaa" in f[0].note and "bbbbbbbbbbbb" in f[0].note
    f = C.compare(b, retrained, match="model")
    assert statuses(f) == [] and C.exit_code(f) == C.EXIT_OK
    assert C.exit_code([C.Finding("stale", "x"), C.Finding("regression", "y")]) == C.EXIT_FAIL


def test_random_weights_never_enter_a_baseline_or_a_comparison(base_cards):
    rnd = card(model="r", weights="random")
    b = C.make_baseline(base_cards + [rnd])
    assert [e["model"] for e in b["entries"]] == ["m", "m"]
    assert b["excluded"] == [{"key": rnd["key"], "model": "r", "perturbation": "clean", "level": None,
                              "reason": "random weights (--random-weights)"}]
    f = C.compare(b, base_cards + [rnd, card(model="new")])
    assert [x.what for x in f if x.status == "new"] == ["new synthetic/test clean"]


def test_nothing_matching_is_an_input_error(base_cards):
    b = C.make_baseline(base_cards)
    with pytest.raises(InputError, match="none of the 2 entries of baseline <baseline> match"):
        C.compare(b, [card(model="other")])
    with pytest.raises(InputError, match="--match"):
        C.compare(b, base_cards, match="loose")


def test_incomplete_runs_report_their_aggregates_missing():
    from corruptions import NAMES

    cards = [card()] + [card(level=5.0, name=n, metrics={"abs_rel": 0.6, "rmse": 5.0, "a1": 0.4}) for n in NAMES]
    b = C.make_baseline(cards)
    assert b["aggregates"], "the corruption cards give aggregate scores"
    f = C.compare(b, cards[:-1])
    agg = [x for x in f if x.status == "missing" and x.note.startswith("incomplete")]
    assert agg and {x.metric for x in agg} <= {a["aggregate"] for a in b["aggregates"]}


# ----------------------------------------------------------------- baseline files
def test_baseline_files_are_validated(tmp_path, base_cards):
    good = C.make_baseline(base_cards)
    path = C.write_baseline(tmp_path / "b.json", good)
    assert C.read_baseline(path)["entries"] == json.loads(json.dumps(good["entries"]))
    cases = {
        "missing.json": (None, "does not exist"),
        "bad.json": ("{", "cannot read baseline"),
        "other.json": (json.dumps({"format": "x"}), "is not an rbsfm baseline"),
        "schema.json": (json.dumps({**good, "schema_version": 3}), "schema version 3"),
        "entry.json": (json.dumps({**good, "entries": [{"key": "k"}]}), "entry 0 lacks"),
        "metric.json": (json.dumps({**good, "entries": [{**good["entries"][0], "metrics": {"zz": 1}}]}),
                        "unknown metric\\(s\\) zz"),
        "tol.json": (json.dumps({**good, "tolerances": {"zz": 1}}), "tolerance for unknown metric 'zz'"),
    }
    for name, (text, message) in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        with pytest.raises(InputError, match=message):
            C.read_baseline(tmp_path / name)


def test_saving_needs_real_cards(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        C.save_baseline(str(tmp_path / "none"), str(tmp_path / "b.json"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no result cards"):
        C.save_baseline(str(tmp_path / "empty"), str(tmp_path / "b.json"))
    R.write_card(card(weights="random"), tmp_path / "rnd")
    with pytest.raises(InputError, match="random weights"):
        C.save_baseline(str(tmp_path / "rnd"), str(tmp_path / "b.json"))
    R.write_card(card(), tmp_path / "ok")
    b = C.save_baseline(str(tmp_path / "ok"), str(tmp_path / "b.json"), "rmse=0.5", keep_tolerances={"a1": 0.1})
    assert b["tolerances"] == {"a1": 0.1, "rmse": 0.5} and (tmp_path / "b.json").exists()
    code, findings = C.run_check(str(tmp_path / "b.json"), str(tmp_path / "ok"))
    assert code == 0 and all(f.status == "ok" for f in findings)


# ----------------------------------------------------------------- verdicts
def test_rendered_verdicts(base_cards):
    b = C.make_baseline(base_cards)
    worse = [card(metrics={"abs_rel": 0.5, "rmse": 5.0, "a1": 0.25}), card(model="x|y")]
    f = C.compare(b, worse)
    text = C.render(f, "text")
    assert text.splitlines()[0].split() == ["status", "card", "metric", "baseline", "current", "change",
                                             "tolerance", "note"]
    assert "+25.0%" in text and "-0.25" in text  # relative change for rmse, absolute for a1
    assert text.splitlines()[-1].startswith("rbsfm check: ") and "2 regression" in text and "1 missing" in text
    md = C.render(f, "md")
    assert "x\\|y" in md and md.rstrip().endswith(text.splitlines()[-1].replace("rbsfm check", "**rbsfm check**"))
    js = json.loads(C.render(f, "json"))
    assert js["exit_code"] == 1 and js["counts"]["regression"] == 2 and js["counts"]["new"] == 1
    assert [x["status"] for x in js["findings"]][:3] == ["regression", "regression", "missing"]
    assert C.render([C.Finding("ok", "a")], "text") == "rbsfm check: 1 of 1 baseline values within tolerance"
    assert C.render([C.Finding("ok", "a")], "text", baseline="b.json").endswith("tolerance (baseline b.json)")
    with pytest.raises(InputError, match="--format"):
        C.render(f, "html")


def test_every_finding_names_its_card_and_says_why(base_cards):
    b = C.make_baseline(base_cards)
    two_gone = [card(metrics={"rmse": 4.0}), base_cards[1]]  # abs_rel and a1 absent: two findings, not one
    f = [x for x in C.compare(b, two_gone) if x.status == "missing"]
    assert sorted(x.metric for x in f) == ["a1", "abs_rel"]
    assert all(x.what == "m synthetic/test clean" and x.current is None for x in f)
    stale = C.compare(b, [card(version="p:2;suite:1"), card(level=3.0, version="p:3;suite:1")])
    assert [x.what for x in stale] == ["m synthetic/test clean", "m synthetic/test fog@3"]
    assert stale[0].note == "baseline protocol p:1;suite:1, cards have p:2;suite:1"
    both = C.compare(b, [card(version="p:2;suite:1"), card(version="p:3;suite:1"), base_cards[1]])
    assert next(x for x in both if x.status == "stale").note.endswith("cards have p:2;suite:1, p:3;suite:1")
    changed = C.compare(b, [card(sha="b" * 64), card(sha="c" * 64), base_cards[1]])
    cc = next(x for x in changed if x.status == "checkpoint_changed")
    assert cc.what == "m synthetic/test clean"
    assert cc.note == ("baseline weights aaaaaaaaaaaa, cards have bbbbbbbbbbbb, cccccccccccc "
                       "(--match model compares a retrained checkpoint)")


def test_aggregate_findings_carry_their_values():
    from corruptions import NAMES

    cards = [card()] + [card(level=5.0, name=n, metrics={"abs_rel": 0.6, "rmse": 5.0, "a1": 0.4}) for n in NAMES]
    b = C.make_baseline(cards)
    agg = {a["aggregate"]: a for a in b["aggregates"]}
    assert "mu_rmse_natural" in agg and agg["mu_rmse_natural"]["value"] == 5.0
    worse = cards[:1] + [card(level=5.0, name=n, metrics={"abs_rel": 0.6, "rmse": 6.0, "a1": 0.4}) for n in NAMES]
    f = next(x for x in C.compare(b, worse) if x.metric == "mu_rmse_natural")
    assert (f.status, f.what, f.baseline, f.current, f.tolerance) == (
        "regression", "m synthetic/test mu_rmse_natural", 5.0, 6.0, 0.02)
    gone = next(x for x in C.compare(b, cards[:-1]) if x.metric == "mu_rmse_natural")
    assert (gone.status, gone.what, gone.baseline, gone.note) == (
        "missing", "m synthetic/test mu_rmse_natural", 5.0, "incomplete: some of its cards are missing")


def test_minimal_baselines_and_their_files(tmp_path, base_cards):
    minimal = {"format": C.BASELINE_FORMAT, "schema_version": C.BASELINE_SCHEMA}
    (tmp_path / "min.json").write_text(json.dumps(minimal))
    assert C.read_baseline(tmp_path / "min.json") == minimal  # no entries, tolerances or aggregates: fine
    assert [x.status for x in C.compare(minimal, base_cards)] == ["new", "new"]
    good = C.make_baseline(base_cards)
    no_metrics = {**good, "entries": [{**good["entries"][0], "metrics": [1]}]}
    (tmp_path / "nm.json").write_text(json.dumps(no_metrics))
    with pytest.raises(InputError, match="entry 0 lacks a metrics object"):
        C.read_baseline(tmp_path / "nm.json")
    # written where asked (folders made), sorted and indented so that a committed baseline diffs line by line
    path = C.write_baseline(tmp_path / "ci" / "gate" / "b.json", good)
    assert path.read_text() == json.dumps(good, indent=1, sort_keys=True) + "\n"
    assert not list(path.parent.glob(".*.tmp"))


def test_the_verdict_table_shows_every_number(base_cards):
    b = C.make_baseline(base_cards)
    f = C.compare(b, [card(metrics={"abs_rel": 0.5, "rmse": 5.0}), card(level=3.0, sha="b" * 64)])
    text = C.render(f, "text")
    row = next(line for line in text.splitlines() if line.startswith("regression")).split()
    assert row == ["regression", "m", "synthetic/test", "clean", "rmse", "4", "5", "+25.0%", "0.02"]
    absent = next(line for line in text.splitlines() if "metric absent" in line).split()
    assert absent[:6] == ["missing", "m", "synthetic/test", "clean", "a1", "0.5"] and "XXXX" not in text
    assert text.splitlines()[-1] == ("rbsfm check: 1 of 4 baseline values within tolerance, 1 regression, 1 missing, "
                                     "1 checkpoint changed, 1 new")


def test_what_a_baseline_entry_records(tmp_path):
    from corruptions import NAMES

    c = card(metrics={"abs_rel": 0.5, "rmse": 4.0, "a1": None, "seconds": 3.0})
    e = C.make_baseline([c])["entries"][0]
    assert (e["weights"], e["suite"], e["suite_version"], e["protocol_version"]) == \
        ("checkpoint", "s", "1", "p:1;suite:1")
    assert e["metrics"] == {"abs_rel": 0.5, "rmse": 4.0}  # only gated metrics, and no nulls
    assert e["weights_sha256"] == "a" * 64 and e["n_images"] == 4
    bare = dict(card())
    bare.pop("suite")
    assert C._entry(bare)["suite"] is None and C._entry(bare)["suite_version"] is None
    b = C.make_baseline([card(), card(level=3.0, weights="random")])
    assert b["excluded"][0]["level"] == 3.0
    assert __import__("re").fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[+-]\d{4}", b["created"])
    # a plugin model has no checkpoint hash: its aggregates still make a valid (NaN-free) baseline file
    plugin = [card(sha=None)] + [card(level=5.0, name=n, sha=None) for n in NAMES]
    pb = C.make_baseline(plugin)
    assert pb["aggregates"] and all(a["weights_sha256"] is None for a in pb["aggregates"])
    C.write_baseline(tmp_path / "plugin.json", pb)
    assert C.read_baseline(tmp_path / "plugin.json")["aggregates"] == pb["aggregates"]


def test_tolerance_spec_errors_name_the_problem():
    with pytest.raises(InputError, match="not a number: '=0.5'"):
        C.parse_tolerance("rmse==0.5")
    with pytest.raises(InputError, match="unknown metric 'rmsee'"):
        C.parse_tolerance("rmsee=1")


def test_no_match_names_the_baseline_file(tmp_path, base_cards):
    C.write_baseline(tmp_path / "b.json", C.make_baseline(base_cards))
    R.write_card(card(model="other"), tmp_path / "r")
    with pytest.raises(InputError, match=f"entries of baseline {tmp_path / 'b.json'} match"):
        C.run_check(str(tmp_path / "b.json"), str(tmp_path / "r"))
    new = [x for x in C.compare(C.make_baseline(base_cards), base_cards + [card(model="n")]) if x.status == "new"]
    assert new[0].note == "no baseline entry"


def test_the_verdict_tables_to_the_character(base_cards):
    b = C.make_baseline(base_cards)
    f = C.compare(b, [card(metrics={"abs_rel": 0.5, "rmse": 5.0, "a1": 0.5}), base_cards[1], card(model="<b>")])
    md = C.render(f, "md").splitlines()
    assert md[0] == "| status | card | metric | baseline | current | change | tolerance | note |"
    assert md[1] == "|---|---|---|---|---|---|---|---|"
    assert md[2] == "| regression | m synthetic/test clean | rmse | 4 | 5 | +25.0% | 0.02 |  |"
    assert md[3] == "| new | &lt;b&gt; synthetic/test clean |  |  |  |  |  | no baseline entry |"
    assert md[4] == "" and md[5].startswith("**rbsfm check**: ")
    assert C.render([C.Finding("ok", "a")], "md") == "**rbsfm check**: 1 of 1 baseline values within tolerance"
    text = C.render(f, "text").splitlines()
    assert text[0] == "status      card                      metric  baseline  current  change  tolerance  note"
    assert text[1] == "regression  m synthetic/test clean    rmse    4         5        +25.0%  0.02"
    assert text[2] == "new         <b> synthetic/test clean" + " " * 48 + "no baseline entry"  # empty cells padded


def test_defaults_text_verdict_and_the_results_folder(tmp_path, monkeypatch, base_cards):
    f = C.compare(C.make_baseline(base_cards), base_cards[:1])
    assert C.render(f) == C.render(f, "text")
    monkeypatch.chdir(tmp_path)
    for c in base_cards:
        R.write_card(c, tmp_path / "results")  # ./results, where `rbsfm run` writes by default
    C.write_baseline(tmp_path / "b.json", C.make_baseline(base_cards))
    assert C.run_check("b.json")[0] == C.EXIT_OK


def test_a_schema_1_baseline_is_upgraded_once_and_matches_by_the_images_its_cards_scored():
    """A schema-1 baseline says nothing of `images`: read into schema 2's terms (each entry the images of the
    current card of its identity that scored as many images), it gates a limited run as a new one would."""
    limited = []
    for c in (card(), card(level=5.0)):
        c["dataset"]["images"] = "first4"
        c["key"] = cards.job_key(**cards.identity(c))
        limited.append(c)
    base = C.make_baseline(limited)
    old = {**base, "schema_version": 1,
           "entries": [{k: v for k, v in e.items() if k not in ("images", "per_image")} for e in base["entries"]],
           "aggregates": [{k: v for k, v in a.items() if k != "images"} for a in base["aggregates"]]}
    up = C.upgraded(old, [C._entry(c) for c in limited])
    assert up["schema_version"] == C.BASELINE_SCHEMA and {e["images"] for e in up["entries"]} == {"first4"}
    assert C.upgraded(base, []) is base  # a current baseline is read as it is
    assert statuses(C.compare(old, limited)) == []
    worse = [limited[0], {**limited[1], "metrics": {"abs_rel": 0.5, "rmse": 5.0, "a1": 0.5}}]
    assert statuses(C.compare(old, worse)) == [("regression", "rmse")]
    other = [{**c, "n_images": 8} for c in limited]  # as many images as no baseline entry: nothing matches
    with pytest.raises(InputError, match="none of the 2 entries"):
        C.compare(old, other)
