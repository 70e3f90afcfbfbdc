"""The one Table 2 aggregation: tallies of trials add up to the figures of all the trials, and a
stored row's figures give its tally back."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flatcell.evaluation import (
    FIGURES,
    TEXT_COLUMNS,
    Figures,
    Tally,
    pool,
    sort_fabrics,
    trial_figures,
)

GROUPS = [[(True, 1), (True, 2), (False, 3), (True, 2)],
          [(False, 5), (True, 7), (False, 6), (False, 6), (True, 8), (False, 4)],
          [(True, 1)]]


def numpy_figures(trials: list[tuple[bool, int]]) -> dict:
    """What the worker stored before the tally: numpy over the trials."""
    ops = np.array([o for _, o in trials])
    return {"trials": len(trials), "final_success_rate": float(np.mean([s for s, _ in trials])),
            "one_op_success_rate": sum(s and o == 1 for s, o in trials) / len(trials),
            "mean_operations": float(ops.mean()), "std_operations": float(ops.std()),
            "min_operations": int(ops.min()), "max_operations": int(ops.max()),
            "worst_coverage_change": None}


@pytest.mark.parametrize("trials", [*GROUPS, list(itertools.chain(*GROUPS))])
def test_trial_figures_are_numpys(trials: list[tuple[bool, int]]) -> None:
    assert trial_figures(trials).as_dict() == pytest.approx(numpy_figures(trials))


def test_pooled_rows_are_the_pooled_trials() -> None:
    rows = [trial_figures(g) for g in GROUPS]
    pooled = pool(Tally.of_row(r) for r in rows)
    assert pooled.as_dict() == pytest.approx(numpy_figures(list(itertools.chain(*GROUPS))))
    # in any order and grouping
    assert pool(Tally.of_row(r) for r in reversed(rows)).as_dict() == pytest.approx(
        pooled.as_dict())
    assert pool([Tally.of_row(rows[0]) + Tally.of_row(rows[2]), Tally.of_row(rows[1])]
                ).as_dict() == pytest.approx(pooled.as_dict())


def test_a_row_round_trips_and_nothing_is_zero() -> None:
    f = trial_figures(GROUPS[1])
    assert Figures.of_tally(Tally.of_row(f)).as_dict() == pytest.approx(f.as_dict())
    assert pool([]) == Figures(trials=0, final_success_rate=0.0, one_op_success_rate=0.0,
                               mean_operations=0.0, std_operations=0.0, min_operations=0,
                               max_operations=0)
    assert Tally() + Tally.of_row(f) == Tally.of_row(f)


def test_fabric_order() -> None:
    assert sort_fabrics(["IV", "II", "X", "I", "III", "cotton", "IX", "II"]) == [
        "I", "II", "III", "IV", "IX", "X", "cotton"]


def test_every_place_a_row_is_kept_has_the_figures_as_figures_defines_them() -> None:
    """`Figures` is the one definition: the stored row's columns (flatcell.db.models) are held
    to it here; the API's schemas extend it; the job's result and the CLI's table use it."""
    from sqlalchemy import Float, Integer

    from backend.api.schemas import EvaluationFigures, EvaluationPublic, Table2Row
    from flatcell.db.models import EvaluationRow

    columns = EvaluationRow.__table__.columns
    kinds = {int: Integer, float: Float, float | None: Float}
    for name, field in Figures.model_fields.items():
        assert isinstance(columns[name].type, kinds[field.annotation]), name  # type: ignore[index]
        assert columns[name].nullable == (field.annotation == float | None), name
    for schema in (EvaluationPublic, EvaluationFigures, Table2Row):
        assert issubclass(schema, Figures)
    assert list(EvaluationPublic.model_fields)[7:15] == list(FIGURES)  # after the row's key
    f = trial_figures(GROUPS[0])
    assert Figures.of(EvaluationRow(**f.as_dict())) == f
    assert Tally.of_row(EvaluationFigures(**f.as_dict(), rows=1)) == Tally.of_row(f)
    assert list(f.reported()) == list(FIGURES) and len(f.cells()) == len(TEXT_COLUMNS)


def test_the_worst_coverage_change_is_the_least_and_pools_over_rows() -> None:
    """Do no harm: a row keeps its worst trial's final − initial coverage; pooled rows keep the
    worst of all; rows stored without it (None) do not hide another row's."""
    a = trial_figures([(True, 1, 0.20), (True, 2, -0.05), (False, 10, 0.01)])
    b = trial_figures([(True, 1, 0.12), (False, 3, -0.39)])
    old = trial_figures([(True, 1)])
    assert a.worst_coverage_change == pytest.approx(-0.05)
    assert old.worst_coverage_change is None
    assert pool(Tally.of_row(r) for r in (a, old, b)).worst_coverage_change == pytest.approx(-0.39)
    assert pool(Tally.of_row(r) for r in (old, a)).worst_coverage_change == pytest.approx(-0.05)
    assert a.cells()[-1] == "-0.05" and old.cells()[-1] == "–"
