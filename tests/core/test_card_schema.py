"""The card schema (robustbench_sfm/cards.py) as a unit: the key is the hash
an independent re-derivation gives, every identity field moves it and the
optional ones only when set; a card is plain JSON; validation refuses each
kind of bad card and names the field; a card must agree with itself; the
flat row puts the identity first. The on-disk cards of every earlier run
rely on these keys, so they are pinned by the rule, not by the code."""
import hashlib
import json
import math

import numpy as np
import pytest

from robustbench_sfm import cards

IDENT = {"model": "monodepth2", "weights_sha256": "ab" * 32, "dataset": "synthetic@v1", "split": "test",
         "images": None, "perturbation": "fog", "level": 3, "corruption_depth": None, "corrupted_from": None,
         "protocol_version": "kitti_eigen:1;suite:2", "seed": 0}


def rederived_key(ident: dict) -> str:
    """The documented rule (docs/ARCHITECTURE.md, cards): sha256 of the compact, sorted JSON of the
    identity, the optional fields only when set (as strings), level a float, seed an int; 24 hex digits."""
    payload = {k: v for k, v in ident.items() if k not in cards.OPTIONAL_IDENTITY}
    payload["level"] = None if payload["level"] is None else float(payload["level"])
    payload["seed"], payload["protocol_version"] = int(payload["seed"]), str(payload["protocol_version"])
    payload.update({k: str(v) for k, v in ident.items() if k in cards.OPTIONAL_IDENTITY and v is not None})
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:24]


def test_the_key_is_the_documented_hash_of_the_identity():
    key = cards.job_key(**IDENT)
    assert key == rederived_key(IDENT) and len(key) == 24 and int(key, 16) >= 0
    with_images = {**IDENT, "images": "first8", "corrupted_from": "tree:abc"}
    assert cards.job_key(**with_images) == rederived_key(with_images)
    assert cards.job_key(**{**IDENT, "level": None}) == rederived_key({**IDENT, "level": None})


def test_optional_identity_fields_enter_the_key_only_when_set():
    base = cards.job_key(**IDENT)
    absent = {k: v for k, v in IDENT.items() if k not in cards.OPTIONAL_IDENTITY}
    assert cards.job_key(**absent) == base  # an older card without them keeps its key
    for field in cards.OPTIONAL_IDENTITY:
        assert cards.job_key(**{**IDENT, field: "x"}) != base, field
    for field in set(cards.IDENTITY) - set(cards.OPTIONAL_IDENTITY):  # and every required one always
        other = None if field == "level" else ("1" if field in ("seed",) else IDENT[field] + "x")
        assert cards.job_key(**{**IDENT, field: other}) != base, field
    assert cards.job_key(**{**IDENT, "level": 3.0, "seed": "0"}) == base  # the same level and seed, other types


def test_a_key_needs_every_required_field_and_no_other():
    for field in set(cards.IDENTITY) - set(cards.OPTIONAL_IDENTITY):
        with pytest.raises(TypeError, match=f"missing fields \\['{field}'\\]"):
            cards.job_key(**{k: v for k, v in IDENT.items() if k != field})
    with pytest.raises(TypeError, match=r"unknown fields \['colour'\]"):
        cards.job_key(**IDENT, colour="red")


def card(**changes) -> dict:
    c = cards.make_card(
        model={"name": "monodepth2", "weights_sha256": "ab" * 32, "weights": "demo", "meta": {"paper": "P"},
               "config": {"input_size": [96, 320]}, "release": {"name": "mono", "verified": "sha256"}},
        dataset={"name": "synthetic@v1", "split": "test", "kind": "synthetic", "size": [96, 320]},
        perturbation={"kind": "corruption", "name": "fog", "level": 3, "params": {}},
        protocol={"name": "kitti_eigen", "version": "kitti_eigen:1;suite:2"}, seed=0,
        metrics={"rmse": np.float64(2.5), "abs_rel": float("nan")}, n_images=np.int64(4),
        timings={"seconds": 1.5, "device": "cpu", "stages": {"a": 1}}, extra={"flags": ["a", "b"]})
    c.update(changes)
    return c


def test_a_made_card_is_plain_json_keyed_by_its_identity():
    c = card()
    assert c["key"] == cards.job_key(**cards.identity(c)) and c["schema_version"] == cards.SCHEMA_VERSION
    assert c["metrics"] == {"rmse": 2.5, "abs_rel": None} and type(c["n_images"]) is int  # NaN -> null
    assert json.loads(json.dumps(c, allow_nan=False)) == c  # any JSON parser reads it
    assert cards.identity(c)["level"] == 3 and cards.identity(c)["images"] is None
    assert c["flags"] == ["a", "b"] and set(c["versions"]) == {"robustbench_sfm", "python", "torch", "numpy"}


def test_plain_values_of_numpy_and_non_finite_numbers():
    out = cards._floats({1: (np.float32(0.5), np.int64(3), float("inf"), -math.inf, "x", [np.nan])})
    assert out == {"1": [0.5, 3, None, None, "x", [None]]}
    assert type(out["1"][1]) is int


@pytest.mark.parametrize("bad, message", [
    ([], "a card must be a JSON object"),
    ({"schema_version": 3}, "missing field 'key'"),
])
def test_validation_refuses_what_is_not_a_card(bad, message):
    with pytest.raises(cards.CardError, match=f"f.json: {message}"):
        cards.validate_card(bad, "f.json")


def test_validation_names_the_field_with_the_wrong_type():
    assert cards.validate_card(card()) is not None
    for field, value, typ in (("seed", "0", "int"), ("seed", True, "int"), ("model", "x", "dict"),
                              ("n_images", 1.5, "int"), ("metrics", [], "dict")):
        with pytest.raises(cards.CardError, match=f"field '{field}' must be {typ}"):
            cards.validate_card(card(**{field: value}), "f.json")
    with pytest.raises(cards.CardError, match="metric 'rmse' must be a number or null, got '2.5'"):
        cards.validate_card(card(metrics={"rmse": "2.5"}))
    with pytest.raises(cards.NewerSchemaError, match="schema version 99 is newer"):
        cards.validate_card(card(schema_version=99))
    assert cards.validate_card(card(schema_version=max(cards.READS)))


def with_per_image(values, head, n=None) -> dict:
    return card(metrics={"rmse": head}, per_image={"n": len(values) if n is None else n,
                                                    "metrics": {"rmse": cards.encode(values)}})


def test_a_card_must_agree_with_itself():
    cards.check_consistency(with_per_image([1.0, 2.0, float("nan"), 3.0], 2.0))  # NaN: no valid GT, left out
    with pytest.raises(cards.CardError, match="metric rmse is 2.1, but the mean of its 3 per-image values is 2.0"):
        cards.check_consistency(with_per_image([1.0, 2.0, 3.0], 2.1))
    with pytest.raises(cards.CardError, match="per_image.n is 4, but per_image.metrics.rmse holds 3 values"):
        cards.check_consistency(with_per_image([1.0, 2.0, 3.0], 2.0, n=4))
    with pytest.raises(cards.CardError, match="is None, but its per-image values average to 2.0"):
        cards.check_consistency(with_per_image([1.0, 3.0], None))
    cards.check_consistency(with_per_image([float("nan")], None))  # no valid value, no headline: consistent
    with pytest.raises(cards.CardError, match="is not base64"):
        cards.check_consistency(card(metrics={}, per_image={"metrics": {"rmse": "***"}}))
    with pytest.raises(cards.CardError, match="per_image must be an object"):
        cards.check_consistency(card(per_image=[1]))
    cards.check_consistency(card(per_image={"n": 1, "metrics": {"other": cards.encode([5.0])}}))  # no headline


def test_signed_values_are_compared_on_their_magnitude():
    # signed errors averaging to ~0: the tolerance is relative to the mean magnitude (1), not to ~1e-13
    cards.check_consistency(with_per_image([-1.0, 1.0 + 2e-13], 0.0))
    with pytest.raises(cards.CardError):
        cards.check_consistency(with_per_image([-1.0, 1.0], 1e-6))


def test_per_image_values_round_trip_and_pair_by_their_ids():
    values = [0.1, float("nan"), 3e300]
    assert np.array_equal(cards.decode(cards.encode(values)), np.array(values), equal_nan=True)
    ints = cards.decode(cards.encode([1, 2, 70000], "<i4"), "<i4")
    assert ints.dtype == np.int64 and ints.tolist() == [1, 2, 70000]
    assert cards.ids_sha256(["a", "b"]) == hashlib.sha256(b"a\nb").hexdigest() != cards.ids_sha256(["b", "a"])
    c = with_per_image([1.0, 3.0], 2.0)
    assert cards.per_image(c, "rmse").tolist() == [1.0, 3.0] and cards.per_image(c, "a1") is None
    assert cards.per_image(card(), "rmse") is None  # a schema-1 card has no per-image values


def test_the_flat_row_starts_with_the_key_and_the_identity():
    c = card()
    row = cards.flatten_card(c)
    assert list(row)[: 1 + len(cards.IDENTITY)] == ["key", *cards.IDENTITY]
    assert row["weights"] == "demo" and row["kind"] == "corruption" and row["protocol"] == "kitti_eigen"
    assert math.isnan(row["abs_rel"]) and row["rmse"] == 2.5
    assert row["time_seconds"] == 1.5 and "time_device" not in row and "time_stages" not in row  # numbers only
    assert row["model_paper"] == "P" and row["model_input_size"] == "96x320"
    assert row["release"] == "mono (verified by sha256)" and row["dataset_kind"] == "synthetic"
    assert row["dataset_size"] == "96x320" and row["device"] == "cpu" and row["flags"] == "a,b"
    bare = cards.flatten_card(card(model={"name": "m"}, timings={}, flags=[]))
    assert bare["release"] is None and bare["model_input_size"] is None and bare["flags"] == ""


def test_a_card_without_energy_says_it_was_not_measured_and_when_it_was_written():
    import re

    c = cards.make_card(model={"name": "m"}, dataset={"name": "d", "split": "s"},
                        perturbation={"kind": "clean", "name": "clean", "level": None},
                        protocol={"name": "p", "version": "v"}, seed=1, metrics={}, n_images=0)
    assert c["energy"] == {"joules": None, "source": "unavailable", "reason": "not measured"}
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[+-]\d{4}", c["created"]), c["created"]
    assert c["suite"] == {} and c["timings"] == {}
    measured = card()
    measured_energy = cards.make_card(**{k: measured[k] for k in ("model", "dataset", "perturbation", "protocol",
                                                                   "seed", "metrics", "n_images")},
                                      energy={"joules": 2.0, "source": "rapl"})
    assert measured_energy["energy"] == {"joules": 2.0, "source": "rapl"}


def test_required_fields_and_their_top_level_types():
    assert cards.REQUIRED == {"schema_version": int, "key": str, "model": dict, "dataset": dict,
                              "perturbation": dict, "protocol": dict, "seed": int, "metrics": dict, "n_images": int}
    assert cards._top_type(cards.ModelInfo) is dict and cards._top_type(dict[str, float]) is dict
    assert cards._top_type(int) is int and cards._top_type(float | None) is object
    assert cards._top_type(list[str]) is object  # only the required fields' types matter


def test_every_metric_is_checked_not_only_until_the_first_without_a_headline():
    values = {"other": cards.encode([5.0]), "none": cards.encode([float("nan")]), "rmse": cards.encode([1.0, 3.0])}
    for head in ({"none": None, "rmse": 2.5}, {"rmse": 2.5}):
        with pytest.raises(cards.CardError, match="metric rmse is 2.5"):
            cards.check_consistency(card(metrics=head, per_image={"n": None, "metrics": values}))


def test_tiny_values_get_a_tolerance_relative_to_their_size():
    tiny = [1e-12, 3e-12]
    cards.check_consistency(with_per_image(tiny, 2e-12))
    with pytest.raises(cards.CardError):
        cards.check_consistency(with_per_image(tiny, 2e-12 * (1 + 1e-6)))  # 1 ppm off: an edit, at any size
    cards.check_consistency(with_per_image([0.0, 0.0], 0.0))  # all zero: the mean itself


def test_validation_names_the_file_of_an_inconsistent_card():
    with pytest.raises(cards.CardError, match=r"^f\.json: metric rmse is 2\.1"):
        cards.validate_card(with_per_image([1.0, 2.0, 3.0], 2.1), "f.json")


def test_the_flat_row_carries_the_suite_the_evidence_and_the_provenance():
    c = card(suite={"name": "corruptions", "version": "3"}, preview="x.preview.npz",
             attack={"worst_case": {"images_still_improving": 2}}, energy={"joules": 4.0, "source": "rapl"})
    row = cards.flatten_card(c)
    assert row["suite"] == "corruptions" and row["suite_version"] == "3" and row["n_images"] == 4
    assert row["images_still_improving"] == 2 and row["preview"] == "x.preview.npz"
    assert row["created"] == c["created"] and row["rbsfm_version"] == c["versions"]["robustbench_sfm"]
    assert row["energy_j"] == 4.0 and row["energy_source"] == "rapl"
    bare = {k: v for k, v in card().items() if k not in ("suite", "timings", "energy", "versions")}
    row = cards.flatten_card({**bare, "model": {"name": "m", "config": {"input_size": []}}})
    assert row["suite"] is None and row["suite_version"] is None and row["energy_j"] is None
    assert row["rbsfm_version"] is None and row["images_still_improving"] is None and row["model_input_size"] is None
