"""What a job's params are checked against in the database when the job is created, kind by
kind: the learned policies it names are trained (and have a critic where it decides by one), an
rl job's collect jobs hold executed steps, an evaluate job's seed list is stored. The params
themselves are checked by their model (flatcell.jobs.params); these are the checks that need
the database. Each refusal is InvalidInput (422) naming what is wrong."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from flatcell.db.models import Job, SeedList, Step, Trial
from flatcell.errors import InvalidInput
from flatcell.jobs.params import (
    LEARNED_PREFIX,
    EvaluateParams,
    JobParams,
    RLParams,
    decision_fault,
    needing_a_critic,
    parse_learned,
)
from flatcell.policies.registry import learned_policy


def checked_size(session: Session, params: JobParams) -> int:
    """Check the params against the database; the job's size (`JobParams.units`; an evaluate
    job's trials over its stored seed list, read here once)."""
    for name in params.learned_policies():
        if name.startswith(LEARNED_PREFIX):
            _trained(session, name)
    if isinstance(params, RLParams):
        _collected(session, params.collect_jobs)
    if isinstance(params, EvaluateParams):
        seeds = session.get(SeedList, params.seed_list)
        if seeds is None:
            raise InvalidInput(f"unknown seed list {params.seed_list!r}: add it first "
                               f"(POST /api/seed-lists or `flatcell seeds add`)")
        return params.trials_over(len(seeds.seeds))
    return params.units()


def _trained(session: Session, name: str) -> None:
    row = learned_policy(session, name)
    if row is None:
        raise InvalidInput(f"unknown policy {name!r}: no trained checkpoint of that name "
                           f"and version")
    base, options = parse_learned(name)
    own = {**row.config.get("policy", {}), **options}  # its shipped options, then the name's
    needs = needing_a_critic(options)
    if needs and not row.config.get("critic"):
        raise InvalidInput(f"{name!r}: {needs[0]} needs a policy with a critic (one "
                           f"trained by an rl job); {base} has none")
    if fault := decision_fault(own):
        raise InvalidInput(f"{name!r}: {fault}")


def _collected(session: Session, job_ids: list[int]) -> None:
    try:
        jobs = collect_jobs(session, job_ids)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    if executed_steps(session, [j.id for j in jobs]) == 0:
        raise InvalidInput(f"the collect jobs {job_ids} hold no executed steps yet: run them "
                           f"first")


def collect_jobs(session: Session, job_ids: list[int]) -> list[Job]:
    """The named jobs, each a `collect` job of its own (a shard's steps belong to its parent);
    ValueError naming the first that is not."""
    jobs = []
    for jid in job_ids:
        job = session.get(Job, jid)
        if job is None:
            raise ValueError(f"collect job {jid} does not exist")
        if job.kind != "collect":
            raise ValueError(f"job {jid} is a {job.kind} job, not a collect job")
        if job.parent_id is not None:
            raise ValueError(f"job {jid} is a shard of job {job.parent_id}; name the parent")
        jobs.append(job)
    return jobs


def executed_steps(session: Session, job_ids: list[int]) -> int:
    """Steps with an observed reward in these jobs' trials (an RL dataset's tuples)."""
    return int(session.scalar(
        select(func.count(Step.id)).join(Trial, Step.trial_id == Trial.id)
        .where(Trial.job_id.in_(job_ids), Step.status == "ok", Step.reward.is_not(None))) or 0)
