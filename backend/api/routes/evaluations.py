"""Evaluations over REST: the stored Table 2 rows, and the paper's Table 2 and Figure 14 as
the dashboard shows them, pooled here (flatcell.evaluation) so no client computes them again."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.api.deps import JobClient, ReadSession
from backend.api.params import IdFilter
from backend.api.schemas import (
    ByFabric,
    ByFabricRow,
    EvaluationFigures,
    EvaluationFilters,
    EvaluationPublic,
    ListOf,
    Table2Row,
)
from flatcell import evaluation
from flatcell.db.models import EvaluationRow
from flatcell.fields import Text

router = APIRouter(tags=["evaluations"])

Policy = Annotated[Text | None, Query(max_length=255, description="one policy; none: all")]
Fabric = Annotated[Text | None, Query(max_length=255,
                                       description="one fabric type (I, II, …); none: all")]
Tier = Annotated[Text | None, Query(max_length=255, description="one difficulty tier; none: all")]
Shape = Annotated[Text | None, Query(max_length=255, description="one cut piece; none: all")]


def _rows(session: Session, policy: str | None, fabric: str | None, tier: str | None,
          job_id: int | None = None, shape: str | None = None) -> list[EvaluationRow]:
    conds = [c for c in ((EvaluationRow.policy == policy) if policy else None,
                         (EvaluationRow.fabric == fabric) if fabric else None,
                         (EvaluationRow.tier == tier) if tier else None,
                         (EvaluationRow.shape == shape) if shape else None,
                         (EvaluationRow.job_id == job_id) if job_id else None) if c is not None]
    return list(session.scalars(select(EvaluationRow).where(*conds).order_by(EvaluationRow.id)))


def _figures(pooled: evaluation.PolicyFigures) -> dict:
    return {**pooled.figures.as_dict(), "rows": pooled.rows}


@router.get("/evaluations", response_model=ListOf[EvaluationPublic])
def evaluations(session: ReadSession, _: JobClient, policy: Policy = None, fabric: Fabric = None,
                tier: Tier = None, job_id: IdFilter = None, shape: Shape = None) -> object:
    """The stored rows, one per policy and fabric of each evaluate job, oldest first."""
    rows = _rows(session, policy, fabric, tier, job_id, shape)
    return ListOf[EvaluationPublic](data=[EvaluationPublic.model_validate(r) for r in rows],
                                    count=len(rows))


@router.get("/evaluations/table2", response_model=ListOf[Table2Row])
def table2(session: ReadSession, _: JobClient, policy: Policy = None, fabric: Fabric = None,
           tier: Tier = None, shape: Shape = None) -> object:
    """The paper's Table 2: one row per policy, by name. The latest stored row of each
    (policy, fabric, tier, shape) that passes the filters counts (a later evaluation replaces an
    earlier one); a policy's rows are pooled over their trials: rates are shares of all the
    trials, the operations' mean and population standard deviation are those of all the
    trials, min and max over all of them."""
    data = [Table2Row(policy=p.policy, **_figures(p))
            for p in evaluation.table2(_rows(session, policy, fabric, tier, shape=shape))]
    return ListOf[Table2Row](data=data, count=len(data))


@router.get("/evaluations/by-fabric", response_model=ByFabric)
def by_fabric(session: ReadSession, _: JobClient, policy: Policy = None, fabric: Fabric = None,
              tier: Tier = None, shape: Shape = None) -> object:
    """The paper's Figure 14: each policy's figures by fabric type (tiers pooled as in Table
    2), fabrics in order I, II, III, IV, …"""
    grid = evaluation.by_fabric(_rows(session, policy, fabric, tier, shape=shape))
    data = [ByFabricRow(policy=p, cells={fab: EvaluationFigures(**_figures(c))
                                         for fab, c in cells.items()})
            for p, cells in grid.rows]
    return ByFabric(fabrics=grid.fabrics, data=data, count=len(data))


@router.get("/evaluations/filters", response_model=EvaluationFilters)
def filters(session: ReadSession, _: JobClient) -> EvaluationFilters:
    """The policies, fabrics, tiers and shapes of the stored rows, for the tables' filters."""
    def values(column: object) -> list[str]:
        return list(session.scalars(select(column).distinct()))  # type: ignore[call-overload]

    return EvaluationFilters(
        policy=sorted(values(EvaluationRow.policy)),
        fabric=evaluation.sort_fabrics(values(EvaluationRow.fabric)),
        tier=sorted(values(EvaluationRow.tier)),
        shape=sorted(values(EvaluationRow.shape)),
        stored_rows=session.scalar(select(func.count(EvaluationRow.id))) or 0)
