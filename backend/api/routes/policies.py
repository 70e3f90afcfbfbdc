"""Policies: the built-ins and the learned checkpoints, with their training curves."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from backend.api.deps import JobClient, ReadSession
from backend.api.params import NamePath
from backend.api.schemas import ListOf, MetricPoint, PolicyPublic
from flatcell.db.models import PolicyVersion, TrainingMetric
from flatcell.errors import InvalidInput, NotFound
from flatcell.policies import BUILTIN, builtin_version
from flatcell.policies.registry import learned_policy

router = APIRouter(prefix="/policies", tags=["policies"])


@router.get("", response_model=ListOf[PolicyPublic])
def list_policies(session: ReadSession, _: JobClient) -> object:
    out = [PolicyPublic(name=n, version=builtin_version(n), kind="builtin")
           for n in sorted(BUILTIN)]
    for row in session.scalars(select(PolicyVersion).order_by(PolicyVersion.id)):
        out.append(PolicyPublic(name=row.policy_name, version=str(row.version), kind="learned",
                                checkpoint=row.checkpoint, config=row.config,
                                summary=row.summary, created_at=row.created_at))
    return ListOf[PolicyPublic](data=out, count=len(out))


@router.get("/{name:path}/metrics", response_model=ListOf[MetricPoint])
def policy_metrics(session: ReadSession, _: JobClient, name: NamePath) -> object:
    """Per-epoch training curves of a learned policy (learned/NAME@VERSION)."""
    try:
        row = learned_policy(session, name)
    except ValueError as exc:  # options after the name that parse_learned refuses
        raise InvalidInput(str(exc)) from None
    if row is None:
        raise NotFound(f"no learned policy {name!r}")
    points = session.scalars(select(TrainingMetric).where(TrainingMetric.policy_id == row.id)
                             .order_by(TrainingMetric.network, TrainingMetric.name,
                                       TrainingMetric.epoch))
    data = [MetricPoint(network=p.network, name=p.name, epoch=p.epoch, value=p.value)
            for p in points]
    return ListOf[MetricPoint](data=data, count=len(data))
