"""Trials in the worker: resume from the database, run the core's episode, write a Step row
per transition.

A step is written once, after its operation, with the cell's snapshot in the row, so a worker
taking over a job (from any host) resumes each trial after its last stored step. A cell without
snapshots (a real one) resumes from what its camera sees now.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from flatcell.cell import SUCCESS_COVERAGE, Action, Observation, Snapshots
from flatcell.db.models import Step, StepBranch, Trial, utcnow
from flatcell.episode import DoNoHarm, Episode, Seeing, Transition
from flatcell.images import encode_png
from flatcell.perception import Perception, PerceptionSettings
from flatcell.policies import Policy
from flatcell.storage import Store
from worker.branches import try_branches
from worker.context import JobContext, LeaseLost


@dataclass(frozen=True)
class TrialSpec:
    index: int
    policy: str
    fabric: str
    tier: str
    seed: int
    max_ops: int
    shape: str = "square"  # the cut piece (sim/shapes.py)
    sigma_px: float = 0.0  # exploration noise on each coordinate (collect)
    fault_step: int | None = None  # fault drill before this step
    fault_kind: str = "nan"
    branches: int = 0  # other pairs tried from each step's state (collect, sim only)
    branch_sigma_px: float = 12.0
    branch_top: int = 0  # of the branches, the learned policy's next candidate pairs
    appearance: str = "clean"  # a set of sim/appearance.py, drawn with the seed
    perception: str = "auto"  # or white-on-black: never the cell's background model
    do_no_harm: bool = False  # stop a trial that keeps losing coverage (flatcell.episode)


def policy_for(ctx: JobContext, name: str) -> Policy:
    """The job's policy of that name: loaded once per job (`JobContext.policy`)."""
    return ctx.policy(name)


def seeing(ctx: JobContext, *, background: bool = True) -> Seeing:
    return Seeing(PerceptionSettings.of(ctx.settings), background=background)


def _show_decision(ctx: JobContext, obs: Observation, seen: Perception, policy: Policy,
                   action: Action) -> None:
    ctx.view("show_observation", obs.image)
    ctx.view("show_decision", obs.calibration, action=action,
             candidates_px=(seen.candidates.left, seen.candidates.right),
             pn_map=policy.last_map)


class StepImages:
    """A trial's step images, each encoded and stored once: one step's after is the next one's
    before (the same Observation), and a step that was not carried out keeps its before."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._last: tuple[Observation, str] | None = None

    def put(self, obs: Observation) -> str:
        if self._last is not None and self._last[0] is obs:
            return self._last[1]
        sha = self.store.put_step_png(encode_png(obs.image))
        self._last = (obs, sha)
        return sha


def step_row(ctx: JobContext, trial_id: int, t: Transition,
             images: StepImages | None = None) -> Step:
    """The Step row of one transition, its images and replay stored (through ``images``, a
    trial's, each image once)."""
    images = images or StepImages(ctx.store)
    o = t.outcome
    step = Step(trial_id=trial_id, index=t.index,
                before_sha=images.put(t.observation),
                coverage_before=t.seen.coverage, action_px=t.action.as_array().tolist(),
                action_table_m=None if o.table_points is None else o.table_points.round(5).tolist(),
                noise_px=None if t.noise_px is None else t.noise_px.round(3).tolist(),
                peak_force_n=o.peak_force_n, travel_m=o.travel_m, stop_reason=o.stop_reason,
                error=o.error, timings_s={k: round(v, 4) for k, v in o.timings_s.items()},
                status="ok" if o.ok else "failed", state=t.snapshot, outline=t.seen.outline,
                outline_note=t.seen.outline_note)
    if t.recording is not None and t.recording.usable:
        rel = Store.replay_rel(trial_id, t.index)
        t.recording.save(ctx.store.path(rel))
        step.replay_file = rel
    if t.next_observation is not None and t.next_seen is not None:
        step.after_sha = images.put(t.next_observation)
        step.coverage_after = t.next_seen.coverage
        step.reward = t.reward
        step.refusal = t.next_seen.refusal
    return step


def run_trial(ctx: JobContext, job_id: int, spec: TrialSpec) -> Trial:
    """Run (or resume, or skip if finished) one trial of a job. The policy is the job's
    (loaded once per job, reset for this trial), asked for only once the trial needs running."""
    with ctx.db.session(write=True) as s:
        trial = s.scalar(select(Trial).where(Trial.job_id == job_id, Trial.index == spec.index))
        if trial is not None and trial.status != "running":
            return trial
        last = s.scalar(select(Step).where(Step.trial_id == trial.id).order_by(
            Step.index.desc()).limit(1)) if trial else None
        start, state = (0, None) if last is None else (last.index + 1, last.state)
    cell = ctx.cell()
    policy = ctx.policy(spec.policy)
    if last is None:
        obs = cell.reset(spec.seed, spec.fabric, spec.tier, spec.appearance, spec.shape)
    else:
        if spec.appearance != "clean" or spec.shape != "square":
            # the trial's piece and picture (and its background) first
            cell.reset(spec.seed, spec.fabric, spec.tier, spec.appearance, spec.shape)
        if isinstance(cell, Snapshots) and state is not None:
            cell.restore(state)
        obs = cell.observe()  # a cell without snapshots: as the camera sees it now
    see = seeing(ctx, background=spec.perception == "auto")
    first = see(obs)  # the episode's first perception too (see_first)
    if trial is None:
        with ctx.db.session(write=True) as s:
            trial = Trial(job_id=job_id, index=spec.index, policy=policy.name,
                          policy_version=policy.version, fabric=spec.fabric, tier=spec.tier,
                          shape=spec.shape, seed=spec.seed, initial_coverage=first.coverage,
                          status="running", appearance=obs.info.get("appearance"))
            s.add(trial)

    trial_id = trial.id  # the number the dashboard, the API and replays give the trial

    def show(step: int, coverage: float, reward: float | None = None) -> None:
        ctx.view("show_status", job_id=job_id, kind=ctx.job_kind, trial=trial_id, step=step,
                 coverage=coverage, reward=reward, policy=policy.name)

    branched: dict[int, list[StepBranch]] = {}

    def proposals(seen: Perception, k: int) -> list:
        pairs = getattr(policy, "candidate_pairs", None)  # learned policies (their critic's)
        return pairs(seen, k) if k and pairs is not None else []

    def decided(k: int, obs: Observation, seen: Perception, action: Action) -> None:
        _show_decision(ctx, obs, seen, policy, action)
        show(k, seen.coverage)
        if spec.branches:
            branched[k] = try_branches(cell, ctx.store, see, trial_id=trial_id, seed=spec.seed,
                                       trial_index=spec.index, step=k, obs=obs, seen=seen,
                                       action=action, count=spec.branches,
                                       sigma_px=spec.branch_sigma_px,
                                       proposals=proposals(seen, spec.branch_top))

    def see_first(o: Observation, last: Perception | None = None) -> Perception:
        """The episode's perceptions, its first (of ``obs``) the one already made."""
        return first if o is obs else see(o, last)

    episode = Episode(cell, policy, seed=spec.seed, trial_index=spec.index, max_ops=spec.max_ops,
                      see=see_first, sigma_px=spec.sigma_px,
                      fault=(spec.fault_step, spec.fault_kind),
                      record_fps=ctx.settings.replay_fps, check=ctx.check, on_decision=decided,
                      harm=DoNoHarm() if spec.do_no_harm else None)
    images = StepImages(ctx.store)
    for t in episode.run(obs, start=start):
        if t.next_seen is not None:
            show(t.index, t.next_seen.coverage, t.reward)
        step = step_row(ctx, trial.id, t, images)
        ctx.check()
        try:
            with ctx.db.session(write=True) as s:
                s.add(step)
                s.add_all(branched.pop(t.index, []))
        except IntegrityError:
            raise LeaseLost(f"step {t.index} of trial {trial.id} was already written") from None
        if t.ok and t.next_seen is not None and t.next_seen.coverage < SUCCESS_COVERAGE:
            ctx.between()  # an urgent job may borrow the cell before the next operation
    with ctx.db.session(write=True) as s:
        row = s.get(Trial, trial.id)
        assert row is not None
        steps = list(s.scalars(select(Step).where(Step.trial_id == row.id).order_by(Step.index)))
        ok = [st for st in steps if st.status == "ok"]
        row.operations = len(steps)
        row.final_coverage = ok[-1].coverage_after if ok else row.initial_coverage
        row.success = bool(row.final_coverage is not None and episode.status != "refused"
                           and row.final_coverage >= SUCCESS_COVERAGE)
        row.status = episode.status
        row.refusal = episode.refusal
        row.finished_at = utcnow()
        return row
