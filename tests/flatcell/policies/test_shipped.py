"""Shipped policies are registered once, with their curves, from a self-contained data dir."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import PolicyVersion, TrainingMetric
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.jobs.params import validate_params
from flatcell.jobs.service import learned_policy
from flatcell.policies.shipped import SHIPPED, register_shipped


def test_bootstrap_registers_the_shipped_policy_once(settings: Settings, db: Database) -> None:
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir) == [x.policy_name for x in SHIPPED]
    with db.session(write=True) as s:
        assert register_shipped(s, settings.data_dir) == []  # the second run adds nothing
        row = learned_policy(s, "learned/il@1")
        assert row is not None
        assert s.scalar(select(func.count(PolicyVersion.id))) == len(SHIPPED)
        # The data directory holds its own copy: the policy works wherever the data goes.
        assert (settings.data_dir / row.checkpoint).read_bytes() == SHIPPED[0].path.read_bytes()
        assert row.config["crop_side"] and row.config["policy"]["decision"] in ("an", "pn")
        assert row.summary["samples"]["train"] > 0
        curves = set(s.scalars(select(TrainingMetric.network)
                               .where(TrainingMetric.policy_id == row.id)))
        assert curves == {"pn", "an"}
        # The RL rounds carry their parent and their critic, and their curves per iteration.
        rl2 = learned_policy(s, "learned/rl@2")
        assert rl2 is not None and rl2.config["parent"] == "learned/rl@1"
        # Shipped under the names bootstrap gives them, whatever they were trained as.
        assert rl2.summary["trained_parent"] != "learned/rl@1"
        assert rl2.config["policy"]["decision"] == "critic"
        assert rl2.config["critic"] is True and rl2.summary["dataset"]["tuples"] > 0
        assert set(s.scalars(select(TrainingMetric.network).where(
            TrainingMetric.policy_id == rl2.id))) == {"critic", "actor", "critic_val"}


def test_a_learned_policy_takes_decision_options_by_name() -> None:
    ok = validate_params("flatten", {"policy": "learned/il@1?decision=pn&avoid_repeats=false",
                                     "trials": 1})
    assert ok["policy"] == "learned/il@1?decision=pn&avoid_repeats=false"
    with pytest.raises(InvalidInput, match="unknown option 'greedy'"):
        validate_params("flatten", {"policy": "learned/il@1?greedy=true", "trials": 1})
    with pytest.raises(InvalidInput, match="decision='best'"):
        validate_params("evaluate", {"policies": ["learned/il@1?decision=best"]})
