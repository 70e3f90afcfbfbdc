"""The policy registry: learned checkpoints as `learned/NAME@VERSION` rows, and the one way
from a policy's name to a Policy (`load_policy`; `PolicyCache` keeps each a job uses).

A version is claimed in the same transaction that registers it, and its file is named by the
job that trained it (`checkpoints/NAME-job-ID.pt`), written before that transaction: two jobs
that train under one name (on PostgreSQL, on two machines) never write the same file, and the
later one takes the next version. Every row records its file's SHA-256 and format version, so
a file replaced under the same name is told apart (see flatcell.policies.shipped).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell import images
from flatcell.cell import Cell, OracleAccess
from flatcell.config import Settings
from flatcell.db.models import PolicyVersion, TrainingMetric
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.fields import INT32_MAX
from flatcell.jobs.params import LEARNED_PREFIX, parse_learned
from flatcell.learning import CHECKPOINT_FORMAT
from flatcell.policies import ORACLE, Policy, make_policy
from flatcell.storage import Store

CLAIM_ATTEMPTS = 5  # a version taken by a concurrent registration: try the next one


def file_sha256(path: Path) -> str:
    with path.open("rb") as f:
        return images.file_sha256(f)


def learned_policy(session: Session, name: str) -> PolicyVersion | None:
    """The registered checkpoint behind learned/NAME@VERSION (options aside), or None."""
    base, _, version = parse_learned(name)[0].removeprefix(LEARNED_PREFIX).partition("@")
    # ASCII digits only ("²".isdigit() is true, int("²") fails), and what the column holds.
    if not (version.isascii() and version.isdigit() and len(version) <= 10) \
            or int(version) > INT32_MAX:
        return None
    return session.scalar(select(PolicyVersion).where(PolicyVersion.name == base,
                                                      PolicyVersion.version == int(version)))


def checkpoint_file(store: Store, row: PolicyVersion) -> Path:
    """The file of a registered checkpoint: the one reading of `PolicyVersion.checkpoint` (a
    path relative to the data directory)."""
    return store.path(row.checkpoint)


def load_policy(name: str, *, db: Database, store: Store, settings: Settings,
                cell: Callable[[], Cell] | None = None,
                overrides: Mapping[str, Any] | None = None) -> Policy:
    """The Policy a name asks for, for the worker, the suggester and the benches alike.

    - ``learned/NAME@VERSION[?options]``: the registered checkpoint, with the options its name
      sets, then ``overrides`` (the suggester's ``avoid_repeats=False``); the rest are the
      checkpoint's own. An unknown name or version is InvalidInput; an unreadable file is the
      checkpoint's `Unreadable`, named by the policy, never by its path.
    - ``oracle``: the cell's (``cell()``, one with OracleAccess), on the labelling page's grid
      (FLATCELL_CANDIDATE_SPACING_PX, FLATCELL_CENTER_BAND_PX).
    - a built-in (random, wrinkle): made fresh.
    """
    if name.startswith(LEARNED_PREFIX):
        try:
            options: dict[str, Any] = dict(parse_learned(name)[1])
        except ValueError as exc:
            raise InvalidInput(str(exc)) from None
        with db.session() as s:
            row = learned_policy(s, name)
            if row is None:
                raise InvalidInput(f"unknown policy {name!r}: no trained checkpoint of that "
                                   f"name and version")
            path, version = checkpoint_file(store, row), str(row.version)
        from flatcell.policies.learned import LearnedPolicy  # torch: only when one is used

        return LearnedPolicy(path, name=name, version=version, **{**options, **(overrides or {})})
    if name == ORACLE:  # it sees the grid the labelling page shows
        made = cell() if cell is not None else None
        if not isinstance(made, OracleAccess):
            kind = "none" if made is None else made.kind
            raise InvalidInput(f"the oracle needs a simulated cell; this worker's is {kind}")
        return made.oracle(spacing_px=settings.candidate_spacing_px,
                           band_px=settings.center_band_px)
    try:
        return make_policy(name)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None


class PolicyCache:
    """The policies one job uses, each loaded once (a checkpoint is read once per job, not once
    per trial) and `reset` each time it is handed out again, so every trial starts as a freshly
    loaded policy would."""

    def __init__(self, load: Callable[[str], Policy]) -> None:
        self._load = load
        self._policies: dict[str, Policy] = {}

    def get(self, name: str) -> Policy:
        policy = self._policies.get(name)
        if policy is None:
            policy = self._policies[name] = self._load(name)
        else:
            policy.reset()
        return policy

    def __contains__(self, name: object) -> bool:
        return name in self._policies


def next_version(session: Session, name: str) -> int:
    return (session.scalar(select(func.max(PolicyVersion.version))
                           .where(PolicyVersion.name == name)) or 0) + 1


def register_policy_version(session: Session, *, name: str, version: int, checkpoint: str,
                            config: dict, summary: dict, curves: dict[str, dict[str, list[float]]],
                            job_id: int | None = None, sha256: str | None = None,
                            format_version: int = CHECKPOINT_FORMAT) -> PolicyVersion:
    """A learned checkpoint as learned/NAME@VERSION, with its per-epoch training curves."""
    row = PolicyVersion(name=name, version=version, checkpoint=checkpoint, config=config,
                        summary=summary, job_id=job_id, sha256=sha256,
                        format_version=format_version)
    session.add(row)
    session.flush()
    points = [{"policy_id": row.id, "network": net, "name": metric, "epoch": i + 1,
               "value": float(v)}
              for net, curve in curves.items() for metric, values in curve.items()
              for i, v in enumerate(values) if math.isfinite(v)]  # nan: no point
    if points:  # one executemany: a shipped policy has thousands (ORM objects took seconds)
        session.execute(insert(TrainingMetric), points)
    return row


def job_checkpoint_rel(name: str, job_id: int) -> str:
    return f"checkpoints/{name}-job-{job_id}.pt"


def register_trained(db: Database, store: Store, *, name: str, job_id: int,
                     save: Callable[[Path], None], config: dict, summary: dict,
                     curves: dict[str, dict[str, list[float]]]) -> str:
    """Write a job's checkpoint (``save(path)``, no transaction open) to the job's own file,
    then claim the next version of ``name`` and register it; returns learned/NAME@VERSION.
    A job taken over and run again registers once: its earlier version is returned."""
    rel = job_checkpoint_rel(name, job_id)
    path = store.path(rel)
    path.parent.mkdir(parents=True, exist_ok=True)
    save(path)
    sha = file_sha256(path)

    def claim(s: Session) -> str:
        mine = s.scalar(select(PolicyVersion).where(PolicyVersion.name == name,
                                                    PolicyVersion.job_id == job_id))
        if mine is not None:
            mine.sha256 = sha  # the file was written again by this run
            return mine.policy_name
        row = register_policy_version(s, name=name, version=next_version(s, name),
                                      checkpoint=rel, config=config, summary=summary,
                                      curves=curves, job_id=job_id, sha256=sha)
        return row.policy_name

    for attempt in range(CLAIM_ATTEMPTS):
        try:
            return db.run(claim, what=f"register {name}")
        except IntegrityError:  # another job claimed that version between our read and insert
            if attempt == CLAIM_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")
