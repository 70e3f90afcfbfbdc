"""Trials: a seeded start, a policy acting until 95% coverage or max_ops, one step row each.

A step is written once, after its operation, with the simulator state saved beside it, so a
worker taking over a job resumes each trial after its last completed step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from flatcell.cell import SUCCESS_COVERAGE, Action, Observation, reward
from flatcell.db.models import Step, Trial, utcnow
from flatcell.images import encode_png
from flatcell.perception import Perception, perceive
from flatcell.errors import InvalidInput
from flatcell.jobs.params import LEARNED_PREFIX, parse_learned
from flatcell.jobs.service import learned_policy
from flatcell.policies import Policy, make_policy
from worker.context import JobContext, LeaseLost


@dataclass(frozen=True)
class TrialSpec:
    index: int
    policy: str
    fabric: str
    tier: str
    seed: int
    max_ops: int
    sigma_px: float = 0.0  # exploration noise on each coordinate (collect)
    fault_step: int | None = None  # fault drill: NaN in the sim before this step


def policy_for(ctx: JobContext, name: str) -> Policy:
    if name.startswith(LEARNED_PREFIX):
        from flatcell.policies.learned import LearnedPolicy

        with ctx.db.session() as s:
            row = learned_policy(s, name)
        if row is None:
            raise InvalidInput(f"unknown policy {name!r}")
        # The options the name asks for; the rest are the checkpoint's own.
        return LearnedPolicy(ctx.settings.data_dir / row.checkpoint, name=name,
                             version=str(row.version), **parse_learned(name)[1])
    if name == "oracle":  # it sees the grid the labelling page shows
        return make_policy(name, cell=ctx.cell(), spacing_px=ctx.settings.candidate_spacing_px,
                           band_px=ctx.settings.center_band_px)
    return make_policy(name)


def _see(ctx: JobContext, image: np.ndarray) -> Perception:
    s = ctx.settings
    return perceive(image, full_area_px=ctx.cell().full_area_px,
                    spacing_px=s.candidate_spacing_px, band_px=s.center_band_px)


def _state_file(ctx: JobContext, trial_id: int, index: int) -> Path:
    return ctx.state_dir / "steps" / f"trial{trial_id}" / f"step{index}.npy"


def replay_file(ctx: JobContext, trial_id: int, index: int) -> Path:
    return ctx.settings.data_dir / "replays" / f"trial{trial_id}" / f"step{index}.npz"


def _show_decision(ctx: JobContext, obs: Observation, seen: Perception, policy: Policy,
                   action: Action) -> None:
    ctx.view("show_observation", obs.image)
    ctx.view("show_decision", obs.calibration, action_px=action.as_array(),
             candidates_px=(seen.candidates.left, seen.candidates.right),
             pn_map=policy.last_map)


def run_trial(ctx: JobContext, job_id: int, spec: TrialSpec) -> Trial:
    """Run (or resume, or skip if finished) one trial of a job."""
    cell = ctx.cell()
    policy = policy_for(ctx, spec.policy)
    with ctx.db.session(write=True) as s:
        trial = s.scalar(select(Trial).where(Trial.job_id == job_id, Trial.index == spec.index))
        if trial is not None and trial.status != "running":
            return trial
        done = list(s.scalars(select(Step).where(Step.trial_id == trial.id)
                              .order_by(Step.index))) if trial else []
    if trial is None or not done:
        obs = cell.reset(spec.seed, spec.fabric, spec.tier)
    else:
        cell.reset(spec.seed, spec.fabric, spec.tier)  # the right model, then the saved state
        cell.restore_state(np.load(_state_file(ctx, trial.id, done[-1].index)))
        obs = cell.observe()
    seen = _see(ctx, obs.image)
    if trial is None:
        with ctx.db.session(write=True) as s:
            trial = Trial(job_id=job_id, index=spec.index, policy=policy.name,
                          policy_version=policy.version, fabric=spec.fabric, tier=spec.tier,
                          seed=spec.seed, initial_coverage=seen.coverage, status="running")
            s.add(trial)
    status = "done"
    show = lambda step, coverage, reward=None: ctx.view(  # noqa: E731
        "show_status", job_id=job_id, kind=ctx.job_kind, trial=spec.index, step=step,
        coverage=coverage, reward=reward, policy=policy.name)
    show(len(done), seen.coverage)
    for k in range(len(done), spec.max_ops):
        if seen.coverage >= SUCCESS_COVERAGE:
            break
        ctx.check()
        rng = np.random.default_rng([spec.seed, spec.index, k])
        action = policy.act(seen, rng)
        noise = None
        if spec.sigma_px > 0:
            noise = rng.normal(0.0, spec.sigma_px, size=4)
            lim = float(obs.image.shape[0] - 1)
            action = Action.from_array(np.clip(action.as_array() + noise, 0.0, lim))
        if spec.fault_step == k:
            cell.data.qvel[cell.vert_dadr[0]] = np.nan
        before_sha = ctx.store.put_step_png(encode_png(obs.image))
        _show_decision(ctx, obs, seen, policy, action)
        show(k, seen.coverage)
        cell.start_recording(ctx.settings.replay_fps)
        try:
            outcome = cell.execute(action)
        finally:
            record = cell.stop_recording()
        step = Step(trial_id=trial.id, index=k, before_sha=before_sha,
                    coverage_before=seen.coverage, action_px=action.as_array().tolist(),
                    action_table_m=None if outcome.table_points is None
                    else outcome.table_points.round(5).tolist(),
                    noise_px=None if noise is None else noise.round(3).tolist(),
                    peak_force_n=outcome.peak_force_n, travel_m=outcome.travel_m,
                    stop_reason=outcome.stop_reason, error=outcome.error,
                    timings_s={k2: round(v, 4) for k2, v in outcome.timings_s.items()})
        if record is not None and record.usable:
            path = replay_file(ctx, trial.id, k)
            record.save(path)
            step.replay_file = str(path.relative_to(ctx.settings.data_dir))
        if outcome.ok:
            obs = cell.observe()
            after = _see(ctx, obs.image)
            step.status = "ok"
            step.after_sha = ctx.store.put_step_png(encode_png(obs.image))
            step.coverage_after = after.coverage
            step.reward = reward(seen.coverage, after.coverage)
            path = _state_file(ctx, trial.id, k)
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, cell.save_state())
            step.state_file = str(path.relative_to(ctx.settings.data_dir))
            show(k, after.coverage, step.reward)
            seen = after
        else:
            step.status = "failed"
        ctx.check()
        try:
            with ctx.db.session(write=True) as s:
                s.add(step)
        except IntegrityError:
            raise LeaseLost(f"step {k} of trial {trial.id} was already written") from None
        if not outcome.ok:
            if outcome.stop_reason == "unstable":
                status = "failed"
                break
            # unreachable or off the table: the policy tries again from the same state
    with ctx.db.session(write=True) as s:
        t = s.get(Trial, trial.id)
        assert t is not None
        steps = list(s.scalars(select(Step).where(Step.trial_id == t.id)))
        ok = [st for st in steps if st.status == "ok"]
        t.operations = len(steps)
        t.final_coverage = ok[-1].coverage_after if ok else t.initial_coverage
        t.success = bool(t.final_coverage is not None and t.final_coverage >= SUCCESS_COVERAGE)
        t.status = status
        t.finished_at = utcnow()
        return t
