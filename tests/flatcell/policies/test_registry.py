"""One way from a policy's name to a Policy (load_policy), and a job's policies loaded once."""

from __future__ import annotations

import numpy as np
import pytest

from flatcell.cell import Action
from flatcell.config import Settings
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.perception import Perception
from flatcell.policies import Policy
from flatcell.policies.random_pair import RandomPair
from flatcell.policies.registry import (
    PolicyCache,
    checkpoint_file,
    learned_policy,
    load_policy,
)
from flatcell.policies.shipped import register_shipped
from flatcell.policies.wrinkle import WrinkleBaseline
from flatcell.storage import Store


@pytest.fixture
def shipped(settings: Settings, db: Database) -> None:
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)


def load(name: str, settings: Settings, db: Database, **kw: object) -> Policy:
    return load_policy(name, db=db, store=Store(settings.data_dir), settings=settings,
                       **kw)  # type: ignore[arg-type]


def test_a_learned_name_loads_its_registered_checkpoint_with_its_options(
        settings: Settings, db: Database, shipped: None) -> None:
    from flatcell.policies.learned import LearnedPolicy

    with db.session() as s:
        row = learned_policy(s, "learned/rl@2")
        assert row is not None
        # The one reading of a row's checkpoint: the data directory's own copy.
        path = checkpoint_file(Store(settings.data_dir), row)
    assert path == settings.data_dir / row.checkpoint and path.is_file()
    own = load("learned/rl@2", settings, db)
    assert isinstance(own, LearnedPolicy)
    assert (own.name, own.version, own.decision, own.avoid_repeats) == (
        "learned/rl@2", "2", "critic", True)
    asked = load("learned/rl@2?decision=pn&top_k=4", settings, db,
                 overrides={"avoid_repeats": False})
    assert isinstance(asked, LearnedPolicy)
    assert (asked.name, asked.decision, asked.top_k, asked.avoid_repeats) == (
        "learned/rl@2?decision=pn&top_k=4", "pn", 4, False)


def test_unknown_names_and_an_oracle_without_a_simulated_cell_are_refused(
        settings: Settings, db: Database, shipped: None) -> None:
    for name, words in [("learned/nope@1", "unknown policy 'learned/nope@1'"),
                        ("learned/il@9", "no trained checkpoint"),
                        ("learned/il@1?magic=1", "unknown option 'magic'"),
                        ("magic", "unknown policy 'magic'"),
                        ("oracle", "the oracle needs a simulated cell")]:
        with pytest.raises(InvalidInput, match=words):
            load(name, settings, db)


def test_built_ins_by_name(settings: Settings, db: Database) -> None:
    assert isinstance(load("random", settings, db), RandomPair)
    assert isinstance(load("wrinkle", settings, db), WrinkleBaseline)


class Counted(Policy):
    name, version = "counted", "1"

    def __init__(self) -> None:
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        raise NotImplementedError


def test_a_cache_loads_each_name_once_and_resets_it_for_each_later_use() -> None:
    loads: list[str] = []

    def loader(name: str) -> Policy:
        loads.append(name)
        return Counted()

    cache = PolicyCache(loader)
    first = cache.get("a")
    assert "a" in cache and "b" not in cache
    assert cache.get("a") is first and cache.get("a") is first
    cache.get("b")
    assert loads == ["a", "b"]
    assert isinstance(first, Counted) and first.resets == 2  # a fresh load needs none


def test_a_learned_policy_reset_forgets_its_trial(settings: Settings, db: Database,
                                                   shipped: None) -> None:
    """What a cached policy carries between trials: reset leaves it as freshly loaded."""
    policy = load("learned/il@1", settings, db)
    fresh = vars(load("learned/il@1", settings, db)).copy()
    policy._failed.append(np.zeros(4))  # type: ignore[attr-defined]
    policy._last = (np.zeros(4), 0.5)  # type: ignore[attr-defined]
    policy.reset()
    state = vars(policy)
    assert state["_failed"] == [] and state["_last"] is None
    assert set(state) == set(fresh)  # nothing else a trial leaves behind
