"""The paper's Table 2 and Figure 14, computed in one place for the worker and the API.

Every figure of a Table 2 row comes from a `Tally`: counts, the mean operation count and the
sum of squared deviations from it (M2). Tallies add exactly (Chan et al.'s parallel update), so
the worker tallies a group's trials one by one and the API adds up stored rows' tallies: a
pooled row is the row of the pooled trials, never an average of averages.

A stored row (`EvaluationRow`) keeps trials, both success rates, the mean, the population
standard deviation and the range, which is all a tally needs: rate × trials gives the counts
back (rounded to whole trials) and trials × std² gives M2.

`Figures` defines a row's figures once: the API's schemas are made from it (they extend it),
the evaluate job's result and the command line's table from its fields (`FIGURES`); the stored
row's columns are held to it by tests/flatcell/test_evaluation.py.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field


class StoredRow(Protocol):
    """What the tables read of a stored evaluation row (`flatcell.db.models.EvaluationRow`),
    besides its `Figures`."""

    @property
    def job_id(self) -> int: ...
    @property
    def policy(self) -> str: ...
    @property
    def fabric(self) -> str: ...
    @property
    def tier(self) -> str: ...
    @property
    def shape(self) -> str: ...
    @property
    def created_at(self) -> dt.datetime: ...


@dataclass(frozen=True)
class Tally:
    """What Table 2 needs of a group of trials, in a form that adds up exactly."""

    trials: int = 0
    successes: int = 0
    one_op_successes: int = 0  # flattened with a single operation
    mean_operations: float = 0.0
    m2_operations: float = 0.0  # sum of squared deviations from the mean
    min_operations: int | None = None
    max_operations: int | None = None
    worst_coverage_change: float | None = None  # the least final − initial coverage

    @classmethod
    def of_trial(cls, *, success: bool, operations: int,
                 coverage_change: float | None = None) -> Tally:
        return cls(trials=1, successes=int(success),
                   one_op_successes=int(success and operations == 1),
                   mean_operations=float(operations), min_operations=operations,
                   max_operations=operations, worst_coverage_change=coverage_change)

    @classmethod
    def of_row(cls, row: object) -> Tally:
        """The tally of a row's figures (a stored row, `Figures`, a schema): the inverse of
        `Figures.of_tally`."""
        f = Figures.of(row)
        n = f.trials
        if n <= 0:
            return cls()
        return cls(trials=n, successes=round(f.final_success_rate * n),
                   one_op_successes=round(f.one_op_success_rate * n),
                   mean_operations=float(f.mean_operations),
                   m2_operations=n * float(f.std_operations) ** 2,
                   min_operations=f.min_operations, max_operations=f.max_operations,
                   worst_coverage_change=f.worst_coverage_change)

    def __add__(self, other: Tally) -> Tally:
        if not other.trials:
            return self
        if not self.trials:
            return other
        n = self.trials + other.trials
        delta = other.mean_operations - self.mean_operations
        return Tally(
            trials=n, successes=self.successes + other.successes,
            one_op_successes=self.one_op_successes + other.one_op_successes,
            mean_operations=self.mean_operations + delta * other.trials / n,
            m2_operations=(self.m2_operations + other.m2_operations
                           + delta * delta * self.trials * other.trials / n),
            min_operations=min(self.min_operations, other.min_operations),  # type: ignore[type-var]
            max_operations=max(self.max_operations, other.max_operations),  # type: ignore[type-var]
            worst_coverage_change=_least(self.worst_coverage_change,
                                         other.worst_coverage_change))


def _least(a: float | None, b: float | None) -> float | None:
    return b if a is None else a if b is None else min(a, b)


def tally(parts: Iterable[Tally]) -> Tally:
    total = Tally()
    for part in parts:
        total = total + part
    return total


class Figures(BaseModel):
    """One Table 2 row's figures: rates over trials, operations mean ± population std (min–max).
    The API's schemas of rows and tables extend it."""

    model_config = ConfigDict(frozen=True)
    trials: int
    final_success_rate: float
    one_op_success_rate: float
    mean_operations: float
    std_operations: float = Field(description="population standard deviation over the trials")
    min_operations: int
    max_operations: int
    worst_coverage_change: float | None = Field(None, description=(
        "the least final − initial coverage over the trials: below 0, a trial left the cloth "
        "worse than it found it (None: not recorded)"))

    @classmethod
    def of_tally(cls, t: Tally) -> Figures:
        n = t.trials
        return cls(trials=n, final_success_rate=t.successes / n if n else 0.0,
                   one_op_success_rate=t.one_op_successes / n if n else 0.0,
                   mean_operations=t.mean_operations if n else 0.0,
                   std_operations=math.sqrt(max(t.m2_operations, 0.0) / n) if n else 0.0,
                   min_operations=t.min_operations or 0, max_operations=t.max_operations or 0,
                   worst_coverage_change=t.worst_coverage_change)

    @classmethod
    def of(cls, row: object) -> Figures:
        """The figures of anything that has them as attributes (a stored row, a schema)."""
        if isinstance(row, Figures):
            return row
        return cls.model_validate(row, from_attributes=True)

    def as_dict(self) -> dict[str, float | int | None]:
        return {name: getattr(self, name) for name in FIGURES}

    def reported(self) -> dict[str, float | int | None]:
        """As an evaluate job's result gives them: the operations' mean and std to 3 places."""
        worst = self.worst_coverage_change
        return {**self.as_dict(), "mean_operations": round(self.mean_operations, 3),
                "std_operations": round(self.std_operations, 3),
                "worst_coverage_change": None if worst is None else round(worst, 3)}

    def cells(self) -> tuple[str, ...]:
        """As a text table shows them, under `TEXT_COLUMNS`."""
        return (str(self.trials), f"{self.final_success_rate:.0%}",
                f"{self.one_op_success_rate:.0%}", f"{self.mean_operations:.2f}",
                f"{self.std_operations:.2f}", f"{self.min_operations}–{self.max_operations}",
                "–" if self.worst_coverage_change is None
                else f"{self.worst_coverage_change:+.2f}")


FIGURES: tuple[str, ...] = tuple(Figures.model_fields)
TEXT_COLUMNS = ("trials", "final", "one-op", "ops mean", "sd", "range",
                "worst Δcov")  # Figures.cells


def pool(parts: Iterable[Tally]) -> Figures:
    """The figures of several groups of trials taken together: THE Table 2 aggregation."""
    return Figures.of_tally(tally(parts))


def trial_figures(trials: Iterable[tuple[bool, int] | tuple[bool, int, float | None]]
                  ) -> Figures:
    """Table 2 figures of (success, operations[, final − initial coverage]) per trial (the
    worker's evaluate job)."""
    return pool(Tally.of_trial(success=bool(t[0]), operations=int(t[1]),
                               coverage_change=t[2] if len(t) > 2 else None)
                for t in trials)


def latest(rows: Iterable[StoredRow]) -> list[StoredRow]:
    """The newest row of each (policy, fabric, tier, shape): a later evaluation replaces an
    earlier one (newest by time, a tie by the later job)."""
    out: dict[tuple[str, str, str, str], StoredRow] = {}
    for r in rows:
        key = (r.policy, r.fabric, r.tier, r.shape)
        old = out.get(key)
        if old is None or (r.created_at, r.job_id) > (old.created_at, old.job_id):
            out[key] = r
    return list(out.values())


@dataclass(frozen=True)
class PolicyFigures:
    policy: str
    figures: Figures
    rows: int  # stored rows pooled into it


def _pooled(policy: str, rows: Sequence[StoredRow]) -> PolicyFigures:
    return PolicyFigures(policy=policy, figures=pool(Tally.of_row(r) for r in rows), rows=len(rows))


def _by_policy(rows: Iterable[StoredRow]) -> dict[str, list[StoredRow]]:
    out: dict[str, list[StoredRow]] = {}
    for r in rows:
        out.setdefault(r.policy, []).append(r)
    return dict(sorted(out.items()))


def table2(rows: Iterable[StoredRow]) -> list[PolicyFigures]:
    """Table 2: one row per policy (by name), pooling the latest row of each of its fabrics and
    tiers. Filter the rows by policy, fabric or tier first: the filters are on the key of
    `latest`, so filtering before is filtering the table."""
    return [_pooled(p, group) for p, group in _by_policy(latest(rows)).items()]


@dataclass(frozen=True)
class ByFabric:
    fabrics: list[str]
    rows: list[tuple[str, dict[str, PolicyFigures]]]  # (policy, its cells by fabric)


def by_fabric(rows: Iterable[StoredRow]) -> ByFabric:
    """Figure 14: final success per policy and fabric type (the latest row of each tier
    pooled); a fabric a policy was not evaluated on has no cell."""
    kept = latest(rows)
    fabrics = sort_fabrics(r.fabric for r in kept)
    out = []
    for p, group in _by_policy(kept).items():
        cells = {}
        for fab in fabrics:
            here = [r for r in group if r.fabric == fab]
            if here:
                cells[fab] = _pooled(p, here)
        out.append((p, cells))
    return ByFabric(fabrics=fabrics, rows=out)


_ROMAN = {"I": 1, "V": 5, "X": 10, "L": 50, "C": 100}


def _roman(s: str) -> int | None:
    if not re.fullmatch(r"[IVXLC]+", s):
        return None
    total = 0
    for i, ch in enumerate(s):
        v = _ROMAN[ch]
        total += -v if i + 1 < len(s) and _ROMAN[s[i + 1]] > v else v
    return total


def sort_fabrics(fabrics: Iterable[str]) -> list[str]:
    """Fabric codes in order: I, II, III, IV, …, then anything else alphabetically."""
    def key(f: str) -> tuple[int, int, str]:
        r = _roman(f)
        return (0, r, "") if r is not None else (1, 0, f)

    return sorted(set(fabrics), key=key)
