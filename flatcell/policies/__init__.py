"""Policies choose the two points: `act(perception, rng) → Action`.

Built-ins: `random` (a uniform pair of candidates), `wrinkle` (the paper's Table 2 dual-arm
wrinkle-detection baseline, our implementation). The `oracle` comes from a cell that has
`OracleAccess` (the simulated one).
Learned checkpoints register here later. Every policy names itself and its version.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from flatcell.cell import Action
from flatcell.perception import Perception


class NoSafeAction(Exception):
    """The policy will not act: every pair it considered is expected to make the cloth worse
    (do no harm). The episode ends the trial as ``stopped`` with this message."""


class Policy(ABC):
    name: str
    version: str
    # The proposal map behind the last act (learned), for viewers.
    last_map: np.ndarray | None = None

    def reset(self) -> None:  # noqa: B027 - optional
        """A new trial begins: forget what the last one taught (policies with memory)."""

    @abstractmethod
    def act(self, seen: Perception, rng: np.random.Generator) -> Action: ...


POLICIES = {
    "random": "flatcell.policies.random_pair:RandomPair",
    "wrinkle": "flatcell.policies.wrinkle:WrinkleBaseline",
}

ORACLE = "oracle"  # made by a cell with OracleAccess (the simulated one), not by make_policy
ORACLE_VERSION = "1"  # sim.oracle.Oracle's; the core cannot import the simulator to ask it
BUILTIN = (*sorted(POLICIES), ORACLE)  # every policy name a job may ask for, but learned ones


def _policy_class(name: str) -> type[Policy]:
    try:
        module, _, cls = POLICIES[name].partition(":")
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; choose from {sorted(POLICIES)}") from None
    policy_class: type[Policy] = getattr(importlib.import_module(module), cls)
    return policy_class


def builtin_version(name: str) -> str:
    """The version a built-in policy names itself (what its trials and steps record)."""
    return ORACLE_VERSION if name == ORACLE else _policy_class(name).version


def make_policy(name: str, **kwargs: Any) -> Policy:
    return _policy_class(name)(**kwargs)
