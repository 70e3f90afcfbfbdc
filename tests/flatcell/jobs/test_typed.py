"""The params models own every job parameter and default: a stored job parses into its kind's
model (a field added since takes the model's default), each model says what the queue needs of
its kind, and the configs a job fills take every field they share with its params."""

from __future__ import annotations

import pytest

from flatcell.errors import InvalidInput
from flatcell.jobs.params import (
    INTERNAL_KINDS,
    KINDS,
    CollectParams,
    EvaluateParams,
    ExecuteLabelParams,
    FlattenParams,
    RLParams,
    TrainParams,
    parse_params,
    parse_stored,
    validate_params,
)
from tests.flatcell.jobs.test_params import MINIMAL


def test_a_stored_job_parses_into_its_kinds_model_with_the_models_defaults() -> None:
    # an rl job stored before `anchor` and the pn_* weights existed: the model's defaults,
    # where the worker used to fall back to anchor "parent" while the params said "best"
    old_rl = {k: v for k, v in validate_params("rl", MINIMAL["rl"]).items()
              if k not in ("anchor", "anchor_margin", "pn_imitation", "pn_anchor",
                           "critic_action_maps")}
    p = parse_stored("rl", old_rl)
    assert isinstance(p, RLParams)
    assert (p.anchor, p.anchor_margin, p.pn_imitation, p.pn_anchor, p.critic_action_maps) == (
        "best", 0.05, 0.0, 1.0, False)
    # a collect job stored before branches
    old_collect = {"policy": "random", "trials": 4, "fabric": "I", "tier": "buckles",
                   "max_ops": 10, "seed_start": 0, "fault": None, "sigma_px": 6.0,
                   "explore_fraction": 0.5}
    c = parse_stored("collect", old_collect)
    assert isinstance(c, CollectParams)
    assert (c.branches, c.branch_sigma_px, c.branch_top, c.exploration_trials) == (0, 12.0, 0, 2)
    assert isinstance(parse_stored("execute-label", {"annotation_id": 3}), ExecuteLabelParams)


def test_stored_params_that_no_longer_validate_fail_the_job_in_words() -> None:
    with pytest.raises(InvalidInput, match="the stored flatten params are no longer valid: "
                                           "colour: Extra inputs"):
        parse_stored("flatten", {"policy": "random", "trials": 1, "colour": "red"})
    with pytest.raises(InvalidInput, match="unknown job kind 'dance'"):
        parse_stored("dance", {})


def test_clients_cannot_ask_for_an_internal_kind() -> None:
    with pytest.raises(InvalidInput, match="unknown job kind 'execute-label'"):
        parse_params("execute-label", {"annotation_id": 1})


@pytest.mark.parametrize(("kind", "params", "units"), [
    ("generate", {"count": 7}, 7),
    ("label-oracle", {"count": 3}, 3),
    ("flatten", {"policy": "random", "trials": 5}, 5),
    ("collect", {"policy": "random", "trials": 6}, 6),
    ("evaluate", {"policies": ["random", "wrinkle"], "fabrics": ["I", "II"], "seeds": 3}, 12),
    ("train", {"pn_epochs": 4, "an_epochs": 6, "use_projection": False}, 10),
    ("rl", {**MINIMAL["rl"], "pretrain_epochs": 2, "joint_epochs": 5}, 7),
    ("rl", MINIMAL["rl"], 3),  # pre-training's length is known once the parent is loaded
])
def test_each_kind_knows_its_size(kind: str, params: dict, units: int) -> None:
    assert parse_params(kind, params).units() == units


def test_an_evaluation_is_its_policies_fabrics_and_stored_seeds() -> None:
    p = EvaluateParams(policies=["random", "wrinkle"], fabrics=["I", "II", "III"])
    assert p.trials_over(50) == 300
    assert EvaluateParams(policies=["random"], seeds=10).trials_over(50) == 10
    assert EvaluateParams(policies=["random"], seeds=80).trials_over(50) == 50
    assert EvaluateParams(policies=["random"], seeds=2).seeds_of([9, 8, 7]) == [9, 8]
    assert p.seeds_of([9, 8, 7]) == [9, 8, 7]


def test_what_shards_and_what_counts_against_which_quota() -> None:
    models = {**KINDS, **INTERNAL_KINDS}
    assert {k for k, m in models.items() if m.shardable} == {"flatten", "collect", "evaluate"}
    assert {k: (m.quota, m.quota_field) for k, m in models.items() if m.quota} == {
        "generate": ("images", "count"), "label-oracle": ("images", "count"),
        "flatten": ("trials", "trials"), "collect": ("trials", "trials"),
        "evaluate": ("trials", "seeds")}
    for m in models.values():
        assert m.quota_field is None or m.quota_field in m.model_fields


def test_the_learned_policies_a_job_names() -> None:
    assert FlattenParams(policy="learned/il@1?decision=pn", trials=1).learned_policies() == [
        "learned/il@1?decision=pn"]
    assert EvaluateParams(policies=["random", "learned/rl@2"]).learned_policies() == [
        "random", "learned/rl@2"]
    assert RLParams(parent="learned/il@1", collect_jobs=[1]).learned_policies() == [
        "learned/il@1"]
    assert TrainParams().learned_policies() == []


def test_a_fault_drill_belongs_to_its_trial() -> None:
    p = FlattenParams(policy="random", trials=3, fault={"trial": 1, "step": 2})  # type: ignore[arg-type]
    assert p.fault_before(0) is None and p.fault_before(2) is None
    fault = p.fault_before(1)
    assert fault is not None and (fault.step, fault.kind) == (2, "nan")


def test_the_configs_a_job_fills_take_every_field_they_share() -> None:
    torch = pytest.importorskip("torch")  # noqa: F841 - the learning modules need it
    from flatcell.learning.rl import RLConfig
    from flatcell.learning.train import TrainConfig

    train = TrainParams()
    shared = train.shared_with(TrainConfig)
    assert set(shared) == {
        "image_size", "crop_side", "min_grasp_radius", "pn_width", "pn_epochs", "an_epochs",
        "proj_from_epoch", "use_projection", "fusion", "pn_batch", "an_batch", "pn_lr",
        "an_lr", "seed", "device"}
    # the job's defaults, not the library's (TrainConfig's are the paper's: 200/150 epochs)
    assert TrainConfig(**shared).pn_epochs == 40
    rl = RLParams(parent="learned/il@1", collect_jobs=[1])
    assert set(rl.shared_with(RLConfig)) == {
        "pretrain_epochs", "joint_epochs", "critic_lr", "joint_critic_lr", "actor_lr", "pn_lr",
        "batch", "alpha", "anchor", "anchor_margin", "pn_imitation", "pn_anchor", "seed",
        "device"}
