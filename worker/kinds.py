"""What each job kind does, on its params as their model (flatcell.jobs.params), parsed once
when the worker starts the job. Each is resumable: it skips the work already recorded."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from flatcell.annotation.service import record_oracle_label
from flatcell.db.models import Annotation, AnnotationSource, EvaluationRow, Job, SeedList, Trial
from flatcell.errors import InvalidInput
from flatcell.evaluation import trial_figures
from flatcell.ingest import files_first, ingest, prepare_render
from flatcell.jobs.params import (
    CollectParams,
    EpisodeParams,
    EvaluateParams,
    FlattenParams,
    GenerateParams,
    LabelOracleParams,
    RLParams,
    TrainParams,
    parse_stored,
)
from flatcell.jobs.queue import finished_trials, set_progress
from worker.context import JobContext
from worker.episodes import TrialSpec, policy_for, run_trial
from worker.labels import run_execute_label


def run_generate(ctx: JobContext, job: Job, p: GenerateParams, *, label: bool = False) -> dict:
    """Render seeded starts into the labelling queue (and, for label-oracle, label them)."""
    cell = ctx.cell()
    oracle = policy_for(ctx, "oracle") if label else None
    added = labelled = 0
    for i in range(job.progress_done, p.count):
        ctx.between()
        seed = p.seed_start + i
        obs = cell.reset(seed, p.fabric, p.tier, p.appearance, p.shape)
        choice = oracle.oracle.choose(obs) if oracle is not None else None  # type: ignore[attr-defined]
        piece = "" if p.shape == "square" else f"-{p.shape}"
        name = f"sim-{p.fabric}-{p.tier}{piece}-{seed}"
        # Analysed and encoded once, its PNG stored once, all before the write lock.
        prepared = prepare_render(obs.image, ctx.settings, name=name,
                                  full_area_px=obs.full_area_px, background=obs.background,
                                  appearance=obs.info.get("appearance"))
        with files_first(ctx.store, prepared), ctx.db.session(write=True) as s:
            image, created = ingest(s, ctx.store, prepared, ctx.settings,
                                    source="sim", name=name,
                                    fabric_code=p.fabric, full_area_px=cell.full_area_px)
            added += created
            if image.sim_seed is None:  # its start, to execute labels from (worker/labels.py)
                image.sim_seed, image.sim_fabric, image.sim_tier = seed, p.fabric, p.tier
                image.sim_shape = p.shape
            if choice is not None:
                had = s.scalar(select(func.count(Annotation.id)).where(
                    Annotation.image_id == image.id, Annotation.source == AnnotationSource.oracle,
                    Annotation.undone_at.is_(None)))
                if record_oracle_label(s, image, choice.action.left, choice.action.right) \
                        is not None and not had:
                    labelled += 1
            set_progress(s, job.id, i + 1)
    if label:  # an image already in the queue (a generate job's) is labelled all the same
        return {"images_added": added, "labels_added": labelled}
    return {"images_added": added}


def run_label_oracle(ctx: JobContext, job: Job, p: LabelOracleParams) -> dict:
    return run_generate(ctx, job, p, label=True)


def _trial_loop(ctx: JobContext, job: Job, specs: list[TrialSpec]) -> list[Trial]:
    """Run this job's part of the specs: all of them, or a shard's range. A shard writes its
    trials under the parent job, whose progress counts every shard's finished trials."""
    owner = job.parent_id or job.id
    if job.shard_range is not None:
        first, end = job.shard_range
        specs = [sp for sp in specs if first <= sp.index < end]
    trials = []
    for n, spec in enumerate(specs):
        ctx.between()
        trials.append(run_trial(ctx, owner, spec))
        with ctx.db.session(write=True) as s:
            set_progress(s, job.id, n + 1)
            if job.parent_id is not None:
                set_progress(s, owner, finished_trials(s, owner))
    return trials


def _summary(trials: list[Trial]) -> dict:
    ops = [t.operations for t in trials]
    return {"trials": len(trials), "successes": sum(bool(t.success) for t in trials),
            "mean_operations": round(float(np.mean(ops)), 3) if ops else 0.0}


def _episode_spec(p: EpisodeParams, i: int, **kw: Any) -> TrialSpec:
    """Trial ``i`` of a flatten or collect job."""
    return TrialSpec(index=i, policy=p.policy, fabric=p.fabric, tier=p.tier, shape=p.shape,
                     seed=p.seed_start + i, max_ops=p.max_ops, appearance=p.appearance,
                     do_no_harm=p.do_no_harm, **kw)


def _flatten_specs(p: FlattenParams) -> list[TrialSpec]:
    """Each trial, with its fault drill if it has one (collect jobs run none)."""
    return [_episode_spec(p, i, **({} if (f := p.fault_before(i)) is None
                                   else {"fault_step": f.step, "fault_kind": f.kind}))
            for i in range(p.trials)]


def _collect_specs(p: CollectParams) -> list[TrialSpec]:
    """Exploitation trials take the policy's actions; exploration trials add N(0, σ²) px."""
    return [_episode_spec(p, i, sigma_px=p.sigma_px if i < p.exploration_trials else 0.0,
                          branches=p.branches, branch_sigma_px=p.branch_sigma_px,
                          branch_top=p.branch_top)
            for i in range(p.trials)]


def evaluation_seeds(session: Session, p: EvaluateParams) -> list[int]:
    seed_list = session.get(SeedList, p.seed_list)
    if seed_list is None:
        raise InvalidInput(f"no stored seed list {p.seed_list!r}")
    return p.seeds_of(list(seed_list.seeds))


def _evaluate_specs(p: EvaluateParams, seeds: list[int]) -> list[TrialSpec]:
    return [TrialSpec(index=(pi * len(p.fabrics) + fi) * len(seeds) + si, policy=policy,
                      fabric=fabric, tier=p.tier, shape=p.shape, seed=seed, max_ops=p.max_ops,
                      appearance=p.appearance, perception=p.perception,
                      do_no_harm=p.do_no_harm)
            for pi, policy in enumerate(p.policies)
            for fi, fabric in enumerate(p.fabrics)
            for si, seed in enumerate(seeds)]


def run_flatten(ctx: JobContext, job: Job, p: FlattenParams) -> dict:
    return _summary(_trial_loop(ctx, job, _flatten_specs(p)))


def _collect_result(p: CollectParams, trials: list[Trial]) -> dict:
    return {**_summary(trials), "exploration_trials": p.exploration_trials,
            "sigma_px": p.sigma_px, "branches": p.branches}


def run_collect(ctx: JobContext, job: Job, p: CollectParams) -> dict:
    return _collect_result(p, _trial_loop(ctx, job, _collect_specs(p)))


def _change(t: Trial) -> float | None:
    """What the trial did to the cloth: final − initial coverage (None: no final picture)."""
    return None if t.final_coverage is None else t.final_coverage - t.initial_coverage


def evaluation_rows(session: Session, job: Job, p: EvaluateParams, trials: list[Trial]) -> dict:
    """One Table 2 row per policy × fabric of a finished evaluate job, stored once."""
    rows = []
    for policy in p.policies:
        for fabric in p.fabrics:
            group = [t for t in trials if t.policy == policy and t.fabric == fabric]
            figures = trial_figures((bool(t.success), t.operations, _change(t)) for t in group)
            version = group[0].policy_version
            existing = session.scalar(select(EvaluationRow).where(
                EvaluationRow.job_id == job.id, EvaluationRow.policy == policy,
                EvaluationRow.fabric == fabric))
            if existing is None:
                session.add(EvaluationRow(
                    job_id=job.id, policy=policy, policy_version=version, fabric=fabric,
                    tier=p.tier, shape=p.shape, seed_list=p.seed_list, max_ops=p.max_ops,
                    **figures.as_dict()))
            rows.append({"policy": policy, "policy_version": version, "fabric": fabric,
                         **figures.reported()})
    return {"rows": rows}


def run_evaluate(ctx: JobContext, job: Job, p: EvaluateParams) -> dict:
    """Every policy × fabric on the same stored seeds; one Table 2 row per pair (a shard
    leaves the rows to whoever finishes the job's last shard)."""
    with ctx.db.session() as s:
        seeds = evaluation_seeds(s, p)
    specs = _evaluate_specs(p, seeds)
    if job.parent_id is None:
        with ctx.db.session(write=True) as s:
            set_progress(s, job.id, job.progress_done, len(specs))
    trials = _trial_loop(ctx, job, specs)
    if job.parent_id is not None:
        return _summary(trials)
    with ctx.db.session(write=True) as s:
        return evaluation_rows(s, job, p, trials)


def finalize_sharded(session: Session, parent: Job) -> dict:
    """The result of a sharded job, from all its trials, as if one worker had run it."""
    trials = list(session.scalars(select(Trial).where(Trial.job_id == parent.id)
                                  .order_by(Trial.index)))
    p = parse_stored(parent.kind, parent.params)
    if isinstance(p, EvaluateParams):
        return evaluation_rows(session, parent, p, trials)
    if isinstance(p, CollectParams):
        return _collect_result(p, trials)
    return _summary(trials)


def _train(ctx: JobContext, job: Job, p: TrainParams) -> dict:
    from worker.training import run_train  # torch loads only for training jobs

    return run_train(ctx, job, p)


def _rl(ctx: JobContext, job: Job, p: RLParams) -> dict:
    from worker.rl import run_rl  # torch loads only for training jobs

    return run_rl(ctx, job, p)


# A kind's runner: (the job's context, its row, its params as the kind's model) → its result.
Runner = Callable[[JobContext, Job, Any], dict]

RUNNERS: dict[str, Runner] = {
    "train": _train,
    "generate": run_generate,
    "label-oracle": run_label_oracle,
    "flatten": run_flatten,
    "collect": run_collect,
    "evaluate": run_evaluate,
    "execute-label": run_execute_label,
    "rl": _rl,
}
