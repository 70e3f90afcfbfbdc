"""Shipped policies are registered once, with their curves, from a self-contained data dir."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import PolicyVersion, TrainingMetric
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.jobs.params import validate_params
from flatcell.policies.registry import file_sha256, learned_policy
from flatcell.policies.shipped import SHIPPED, Shipped, register_shipped


def blob(item: Shipped) -> dict:
    return torch.load(item.path, map_location="cpu", weights_only=True)


def as_json(value: object) -> object:
    return json.loads(json.dumps(value))  # as the JSON column keeps it: tuples become lists


def test_bootstrap_registers_the_shipped_policy_once(settings: Settings, db: Database) -> None:
    # What each row holds is checked against the shipped file itself, not against figures of
    # the present release: shipping new weights must not need a test edit.
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir) == [x.policy_name for x in SHIPPED]
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir) == []  # the second run adds nothing
        assert s.scalar(select(func.count(PolicyVersion.id))) == len(SHIPPED)
        for item in SHIPPED:
            row = learned_policy(s, item.policy_name)
            assert row is not None, item.policy_name
            shipped = blob(item)
            # The data directory holds its own copy: the policy works wherever the data goes.
            assert (settings.data_dir / row.checkpoint).read_bytes() == item.path.read_bytes()
            assert row.config["policy"] == as_json(shipped.get("policy", {}))  # its decision
            stored = as_json(shipped["config"])
            assert {k: row.config[k] for k in stored} == stored
            assert row.summary["shipped"] == item.path.name
            curves = set(s.scalars(select(TrainingMetric.network)
                                   .where(TrainingMetric.policy_id == row.id)))
            assert curves == set(shipped.get("curves", {})), item.policy_name
            if "critic" in shipped:  # an RL round: its critic, and its parent as shipped
                assert row.config["critic"] is True and row.config["rl"] == as_json(shipped["rl"])
                parent = shipped["summary"].get("parent")
                assert row.config["parent"] == parent
                # Shipped under the names bootstrap gives them, whatever they were trained as.
                assert parent in {x.policy_name for x in SHIPPED}, (item.policy_name, parent)
            else:
                assert "critic" not in row.config


def test_each_registered_version_records_its_files_hash_and_format(
        settings: Settings, db: Database) -> None:
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
        for item in SHIPPED:
            row = learned_policy(s, item.policy_name)
            assert row is not None and row.format_version == 1
            assert row.sha256 == file_sha256(item.path) == file_sha256(
                settings.data_dir / row.checkpoint)


def _as_if_bootstrapped_with_older_weights(s, settings: Settings, name: str,  # type: ignore[no-untyped-def]
                                           *, record_hash: bool) -> bytes:
    """What a data dir bootstrapped before a release that replaced ``name`` holds."""
    row = learned_policy(s, name)
    old = b"the weights of an older release"
    (settings.data_dir / row.checkpoint).write_bytes(old)
    row.sha256 = hashlib.sha256(old).hexdigest() if record_hash else None
    return old


@pytest.mark.parametrize("record_hash", [True, False], ids=["hashed", "before-hashes"])
def test_a_model_replaced_in_place_becomes_a_new_version(
        settings: Settings, db: Database, record_hash: bool) -> None:
    item = SHIPPED[-1]  # any shipped file: the newest version of its name
    versions = [x.version for x in SHIPPED if x.name == item.name]
    new_name = f"learned/{item.name}@{max(versions) + 1}"
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
        old = _as_if_bootstrapped_with_older_weights(s, settings, item.policy_name,
                                                     record_hash=record_hash)
    said: list[str] = []
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir, say=said.append) == [new_name]
        kept = learned_policy(s, item.policy_name)
        assert kept is not None  # the name keeps the weights it had: runs stay comparable
        assert (settings.data_dir / kept.checkpoint).read_bytes() == old
        new = learned_policy(s, new_name)
        assert new is not None and new.sha256 == file_sha256(item.path)
    assert len(said) == 1 and f"registered as {new_name}" in said[0]
    assert item.path.name in said[0]
    with db.session(write=True) as s:  # known by its content now: nothing again
        assert register_shipped(s, settings.data_dir, say=said.append) == []
    assert len(said) == 1


def test_a_version_registered_before_hashes_with_the_same_file_gets_its_hash(
        settings: Settings, db: Database) -> None:
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
        learned_policy(s, SHIPPED[0].policy_name).sha256 = None  # type: ignore[union-attr]
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir) == []
        assert learned_policy(s, SHIPPED[0].policy_name).sha256 == file_sha256(  # type: ignore[union-attr]
            SHIPPED[0].path)


def test_a_learned_policy_takes_decision_options_by_name() -> None:
    ok = validate_params("flatten", {"policy": "learned/il@1?decision=pn&avoid_repeats=false",
                                     "trials": 1})
    assert ok["policy"] == "learned/il@1?decision=pn&avoid_repeats=false"
    with pytest.raises(InvalidInput, match="unknown option 'greedy'"):
        validate_params("flatten", {"policy": "learned/il@1?greedy=true", "trials": 1})
    with pytest.raises(InvalidInput, match="decision='best'"):
        validate_params("evaluate", {"policies": ["learned/il@1?decision=best"]})
