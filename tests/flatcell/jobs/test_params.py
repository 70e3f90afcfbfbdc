"""Job parameters as a REST client or the CLI sends them: defaults filled in, every fault named by
its field, learned-policy options parsed or refused with the values allowed."""

from __future__ import annotations

from typing import Any

import pytest

from flatcell.errors import InvalidInput
from flatcell.jobs.params import KINDS, parse_learned, validate_params

MINIMAL: dict[str, dict[str, Any]] = {
    "generate": {"count": 2},
    "label-oracle": {"count": 2},
    "flatten": {"policy": "random", "trials": 3},
    "collect": {"policy": "wrinkle", "trials": 3},
    "evaluate": {"policies": ["random"]},
    "train": {},
    "rl": {"parent": "learned/il@1", "collect_jobs": [1]},
}


def refused(kind: str, params: Any) -> InvalidInput:
    with pytest.raises(InvalidInput) as info:
        validate_params(kind, params)
    assert info.value.status_code == 422
    assert str(info.value) == info.value.message
    return info.value


def test_every_kind_has_a_minimal_example() -> None:
    assert set(MINIMAL) == set(KINDS)


def test_defaults_are_filled_in() -> None:
    assert validate_params("generate", {"count": 2}) == {
        "count": 2, "fabric": "I", "tier": "buckles", "shape": "square", "seed_start": 0,
        "appearance": "clean"}
    assert validate_params("label-oracle", {"count": 5, "fabric": "III", "tier": "corner"}) == {
        "count": 5, "fabric": "III", "tier": "corner", "shape": "square", "seed_start": 0,
        "appearance": "clean"}
    assert validate_params("flatten", {"policy": "random", "trials": 3}) == {
        "policy": "random", "trials": 3, "fabric": "I", "tier": "buckles", "shape": "square",
        "max_ops": 10, "seed_start": 0, "fault": None, "appearance": "clean",
        "do_no_harm": True}  # a flatten job is a cell at work: it stops a trial that keeps losing
    collect = validate_params("collect", {"policy": "wrinkle", "trials": 3})
    assert (collect["sigma_px"], collect["explore_fraction"], collect["max_ops"]) == (6.0, 0.5, 10)
    assert (collect["branches"], collect["branch_sigma_px"], collect["branch_top"]) == (0, 12.0, 0)
    assert collect["do_no_harm"] is False  # RL data wants the losses too
    assert validate_params("evaluate", {"policies": ["random", "wrinkle"]}) == {
        "policies": ["random", "wrinkle"], "fabrics": ["I"], "tier": "buckles",
        "shape": "square", "seed_list": "table2", "seeds": None, "max_ops": 10,
        "appearance": "clean", "perception": "auto", "do_no_harm": False}
    train = validate_params("train", {})
    assert {k: train[k] for k in ("name", "sources", "image_size", "crop_side", "pn_epochs",
                                  "an_epochs", "proj_from_epoch", "use_projection", "fusion",
                                  "seed", "device")} == {
        "name": "pa", "sources": ["human", "oracle"], "image_size": 64, "crop_side": 160,
        "pn_epochs": 40, "an_epochs": 40, "proj_from_epoch": 31, "use_projection": True,
        "fusion": "attention", "seed": 0, "device": "cpu"}


def test_a_fault_drill_gets_its_kind() -> None:
    out = validate_params("flatten", {"policy": "random", "trials": 1,
                                      "fault": {"trial": 0, "step": 2}})
    assert out["fault"] == {"trial": 0, "step": 2, "kind": "nan"}


@pytest.mark.parametrize("kind", sorted(MINIMAL))
def test_stored_params_validate_to_themselves(kind: str) -> None:
    """The worker and a resubmission read the stored params: they must stay valid as stored."""
    stored = validate_params(kind, MINIMAL[kind])
    assert validate_params(kind, stored) == stored


def test_json_scalars_from_the_cli_are_taken_as_typed() -> None:
    # `jobs submit -p count=3` sends 3; a query string or form sends "3".
    assert validate_params("generate", {"count": "3"})["count"] == 3


@pytest.mark.parametrize(("kind", "params", "field", "says"), [
    ("generate", {}, "count", "Field required"),
    ("generate", {"count": "many"}, "count", "valid integer"),
    ("generate", {"count": 2.5}, "count", "fractional part"),
    ("generate", {"count": 2, "fabric": "V"}, "fabric", "'I', 'II', 'III' or 'IV'"),
    ("generate", {"count": 2, "tier": "flat"}, "tier", "'buckles', 'corner' or 'crumpled'"),
    ("generate", {"count": 2, "colour": "red"}, "colour", "Extra inputs are not permitted"),
    ("flatten", {"trials": 1}, "policy", "Field required"),
    ("flatten", {"policy": "random", "trials": 1, "fault": {"trial": 0}}, "fault.step",
     "Field required"),
    ("flatten", {"policy": "random", "trials": 1, "fault": {"trial": 0, "step": 0,
                                                            "kind": "inf"}},
     "fault.kind", "'nan'"),
    ("collect", {"policy": "random", "trials": 1, "sigma_px": float("nan")}, "sigma_px", "64"),
    ("collect", {"policy": "random", "trials": 1, "branches": 9}, "branches", "8"),
    ("collect", {"policy": "random", "trials": 1, "branches": 2, "branch_top": 3}, "params",
     "branch_top (3) is more than branches (2)"),
    ("evaluate", {"policies": []}, "policies", "at least 1 item"),
    ("evaluate", {"policies": ["random"], "fabrics": []}, "fabrics", "at least 1 item"),
    ("evaluate", {"policies": ["random", "random"]}, "policies", "a policy is listed twice"),
    ("evaluate", {"policies": ["random"], "fabrics": ["I", "II", "I"]}, "fabrics",
     "a fabric is listed twice"),
    ("train", {"name": "my net"}, "name", "pattern"),
    ("train", {"image_size": 72}, "image_size", "multiple of 16"),
    ("train", {"sources": ["robot"]}, "sources.0", "'human' or 'oracle'"),
    ("train", {"device": "tpu"}, "device", "'cpu' or 'cuda'"),
    ("train", {"pn_lr": 0}, "pn_lr", "greater than 0"),
])
def test_bad_input_is_refused_naming_the_field(kind: str, params: dict[str, Any], field: str,
                                               says: str) -> None:
    message = refused(kind, params).message
    assert message.startswith(f"invalid {kind} params: {field}: ")
    assert says in message
    assert "Value error, " not in message  # pydantic's prefix is stripped for the reader


def test_every_problem_is_named_at_once() -> None:
    message = refused("flatten", {"policy": "random", "trials": 0, "max_ops": 0,
                                  "tier": "flat"}).message
    for field in ("trials", "max_ops", "tier"):
        assert f"{field}: " in message
    assert message.count("; ") == 2


@pytest.mark.parametrize("params", [None, [], "count=2"])
def test_params_that_are_not_an_object_are_refused(params: Any) -> None:
    assert "params: Input should be a valid dictionary" in refused("generate", params).message


def test_an_unknown_kind_names_the_kinds() -> None:
    message = refused("dance", {}).message
    assert message.startswith("unknown job kind 'dance'; choose from ")
    for kind in KINDS:
        assert repr(kind) in message


# (kind, field, extra params, lowest allowed, highest allowed or None)
BOUNDS = [
    ("generate", "count", {}, 1, 100_000),
    ("generate", "seed_start", {"count": 1}, 0, None),
    ("flatten", "trials", {"policy": "random"}, 1, 10_000),
    ("flatten", "max_ops", {"policy": "random", "trials": 1}, 1, 100),
    ("collect", "seed_start", {"policy": "random", "trials": 1}, 0, None),
    ("evaluate", "seeds", {"policies": ["random"]}, 1, 10_000),
    ("evaluate", "max_ops", {"policies": ["random"]}, 1, 100),
    ("train", "image_size", {}, 32, 512),
    ("train", "crop_side", {}, 32, 2048),
    ("train", "min_grasp_radius", {}, 1, 16),
    ("train", "pn_epochs", {}, 1, 1000),
    ("train", "an_batch", {}, 1, 1024),
    ("train", "max_samples", {}, 2, None),
]


@pytest.mark.parametrize(("kind", "field", "extra", "low", "high"), BOUNDS)
def test_integer_bounds(kind: str, field: str, extra: dict[str, Any], low: int,
                        high: int | None) -> None:
    assert validate_params(kind, {**extra, field: low})[field] == low
    message = refused(kind, {**extra, field: low - 1}).message
    assert f"{field}: Input should be greater than or equal to {low}" in message
    if high is not None:
        assert validate_params(kind, {**extra, field: high})[field] == high
        message = refused(kind, {**extra, field: high + 1}).message
        assert f"{field}: Input should be less than or equal to {high}" in message


@pytest.mark.parametrize(("field", "low", "high"), [("sigma_px", 0.0, 64.0),
                                                    ("explore_fraction", 0.0, 1.0)])
def test_collect_noise_bounds(field: str, low: float, high: float) -> None:
    base = {"policy": "random", "trials": 1}
    assert validate_params("collect", {**base, field: low})[field] == low
    assert validate_params("collect", {**base, field: high})[field] == high
    assert f"{field}: " in refused("collect", {**base, field: -0.01}).message
    assert f"{field}: " in refused("collect", {**base, field: high + 0.01}).message


def test_optional_fields_take_null() -> None:
    assert validate_params("train", {"crop_side": None, "max_samples": None})["crop_side"] is None
    assert validate_params("evaluate", {"policies": ["random"], "seeds": None})["seeds"] is None


# ---- policy names ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["random", "wrinkle", "learned/il@1", "learned/pa-rl@12",
                                  "learned/il@1?decision=pn&tta=true"])
def test_known_policy_names_are_kept_as_given(name: str) -> None:
    assert validate_params("flatten", {"policy": name, "trials": 1})["policy"] == name
    assert validate_params("evaluate", {"policies": [name]})["policies"] == [name]


@pytest.mark.parametrize("name", ["nope", "learned/il", "Random", "learned-il@1"])
def test_an_unknown_policy_names_the_choices(name: str) -> None:
    message = refused("flatten", {"policy": name, "trials": 1}).message
    assert f"policy: unknown policy {name!r}; choose from " in message
    assert "'random'" in message and "'wrinkle'" in message
    assert "learned/NAME@VERSION" in message
    listed = refused("evaluate", {"policies": ["random", name]}).message
    assert f"policies: unknown policy {name!r}" in listed


def test_one_learned_policy_with_two_decisions_may_be_compared() -> None:
    names = ["learned/il@1?decision=an", "learned/il@1?decision=pn"]
    assert validate_params("evaluate", {"policies": names})["policies"] == names


def test_learned_names_without_options() -> None:
    assert parse_learned("learned/il@1") == ("learned/il@1", {})
    assert parse_learned("learned/il@1?") == ("learned/il@1", {})


@pytest.mark.parametrize(("query", "options"), [
    ("decision=an", {"decision": "an"}),
    ("decision=pn", {"decision": "pn"}),
    ("snap=true", {"snap": True}),
    ("snap=false", {"snap": False}),
    ("tta=true", {"tta": True}),
    ("avoid_repeats=false", {"avoid_repeats": False}),
    ("decision=pn&snap=false&tta=true&avoid_repeats=true",
     {"decision": "pn", "snap": False, "tta": True, "avoid_repeats": True}),
])
def test_learned_options_parse(query: str, options: dict[str, str | bool]) -> None:
    base, parsed = parse_learned(f"learned/il@3?{query}")
    assert base == "learned/il@3"
    assert parsed == options
    # booleans come back as booleans, ready for LearnedPolicy(**options)
    for key in ("snap", "tta", "avoid_repeats"):
        if key in parsed:
            assert isinstance(parsed[key], bool)


@pytest.mark.parametrize(("query", "says"), [
    ("decision=xx", ("decision='xx' in 'learned/il@1?decision=xx': choose from ['an', 'pn', "
                     "'critic']")),
    ("decision=", "choose from ['an', 'pn', 'critic']"),
    ("top_k=0", "top_k='0' in 'learned/il@1?top_k=0': choose from 1 to 64"),
    ("top_k=many", "choose from 1 to 64"),
    ("snap=yes", "snap='yes' in 'learned/il@1?snap=yes': choose from ['true', 'false']"),
    ("tta=1", "tta='1'"),
    ("avoid_repeats=True", "choose from ['true', 'false']"),  # the values are lower case
    ("snap", "snap=''"),
    ("speed=fast", ("unknown option 'speed' of learned/il@1; choose from "
                    "['avoid_repeats', 'decision', 'guard', 'pairs', 'snap', 'top_k', 'tta', "
                    "'wrinkle']")),
])
def test_bad_learned_options_are_refused_naming_the_allowed_values(query: str, says: str) -> None:
    name = f"learned/il@1?{query}"
    with pytest.raises(ValueError) as info:
        parse_learned(name)
    assert says in str(info.value)
    # …and a job naming it is refused as bad input, with the same words, under its field
    message = refused("flatten", {"policy": name, "trials": 1}).message
    assert message.startswith("invalid flatten params: policy: ") and says in message


def test_rl_params() -> None:
    clean = validate_params("rl", {"parent": "learned/il@1", "collect_jobs": [3, 4]})
    assert clean["pretrain_epochs"] is None and clean["decision"] == "an"  # the parent decides
    assert "must be a learned policy" in refused("rl", {"parent": "wrinkle",
                                                        "collect_jobs": [1]}).message
    assert "listed twice" in refused("rl", {"parent": "learned/il@1",
                                            "collect_jobs": [1, 1]}).message
    assert "collect_jobs" in refused("rl", {"parent": "learned/il@1",
                                            "collect_jobs": []}).message


def test_the_params_offer_the_simulators_tiers_and_shapes() -> None:
    from typing import get_args

    from flatcell.jobs.params import Shape, Tier
    from sim.shapes import SHAPES
    from sim.states import TIERS

    assert get_args(Tier) == TIERS
    assert get_args(Shape) == SHAPES
    assert validate_params("flatten", {"policy": "random", "trials": 1})["shape"] == "square"
    e = refused("evaluate", {"policies": ["random"], "shape": "hexagon"})
    assert "shape" in str(e) and "circle" in str(e)
