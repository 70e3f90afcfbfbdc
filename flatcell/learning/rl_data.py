"""RL datasets from what the worker already stores: the steps of named `collect` jobs.

Each executed operation is one tuple (S, a, R):

- S is rebuilt from the step's stored before-image through the same perception the policy
  used (segmentation, candidate grid) and the same crop, at the networks' size; I_grasp* is
  filled in later from a policy's PN (`Tuples.grasp`), so a round's data is seen through the
  policy being trained.
- a is the action as executed (exploration noise included), normalised like the AN's output.
- R is the stored reward of that operation (`flatcell.cell.reward`).

Steps that did not execute (the arms refused an unreachable pair, the simulation went
unstable) have no after-image and no reward: the cloth's response to that pair was never
observed, so they are left out and counted (`DatasetStats.skipped`). A step is an exploration
step when noise was drawn for it (its trial ran with σ > 0), else an exploitation step. A
step's branches (other pairs tried from its state and undone, `worker.branches`) are
exploration tuples of the same state: they share its S and its ``state_ids`` entry.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from sqlalchemy import select
from sqlalchemy.orm import Session

from flatcell.cell import SUCCESS_COVERAGE
from flatcell.config import Settings
from flatcell.db.models import Step, StepBranch, Trial
from flatcell.images import read_png
from flatcell.jobs.service import collect_jobs
from flatcell.learning.data import crop_for, preprocess
from flatcell.perception import PerceptionSettings, perceive, perceive_outlined
from flatcell.storage import Store


@dataclass
class Tuples:
    seg: np.ndarray  # (N, 1, S, S) float32
    candidates: np.ndarray  # (N, 1, S, S)
    mask: np.ndarray  # (N, 1, S, S)
    action: np.ndarray  # (N, 4) as executed, network-normalised
    policy_action: np.ndarray  # (N, 4) what the policy chose (the action less its noise)
    reward: np.ndarray  # (N,)
    explored: np.ndarray  # (N,) bool
    trial_ids: np.ndarray  # (N,)
    state_ids: np.ndarray  # (N,) the step whose before-state it is: its branches share it
    coverage_after: np.ndarray  # (N,)
    grasp: np.ndarray | None = None  # (N, 1, S, S) I_grasp* of the PN it is seen through
    anchor: np.ndarray | None = None  # (N, 4) the actor's imitation target (`with_anchors`)

    def __len__(self) -> int:
        return len(self.reward)

    def subset(self, idx: np.ndarray) -> Tuples:
        return Tuples(self.seg[idx], self.candidates[idx], self.mask[idx], self.action[idx],
                      self.policy_action[idx], self.reward[idx], self.explored[idx],
                      self.trial_ids[idx], self.state_ids[idx], self.coverage_after[idx],
                      None if self.grasp is None else self.grasp[idx],
                      None if self.anchor is None else self.anchor[idx])

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor]:
        names = ["seg", "candidates", "mask", "action", "policy_action", "reward"]
        out = {k: torch.from_numpy(np.ascontiguousarray(getattr(self, k))).to(device)
               for k in names}
        for k in ("grasp", "anchor"):
            v = getattr(self, k)
            if v is not None:
                out[k] = torch.from_numpy(np.ascontiguousarray(v)).to(device)
        return out


@dataclass
class DatasetStats:
    jobs: list[int]
    tuples: int
    explored: int
    exploited: int
    branched: int  # exploration tuples that are branches of a stored step (worker.branches)
    mean_reward: float
    mean_reward_explored: float | None
    mean_reward_exploited: float | None
    share_explored: float
    skipped: dict[str, int] = field(default_factory=dict)  # steps without a reward, by reason

    def as_dict(self) -> dict:
        return asdict(self)


def stored_steps(session: Session, job_ids: list[int]) -> list[tuple[Step, int, bool]]:
    """(step, trial id, whether the trial's picture was textured) of every step of these jobs'
    trials, in trial then step order."""
    rows = session.execute(
        select(Step, Trial.id, Trial.appearance).join(Trial, Step.trial_id == Trial.id)
        .where(Trial.job_id.in_(job_ids)).order_by(Trial.id, Step.index))
    return [(step, tid, appearance is not None) for step, tid, appearance in rows]


def stored_branches(session: Session, job_ids: list[int]) -> dict[tuple[int, int],
                                                                   list[StepBranch]]:
    """The branches of these jobs' steps, by (trial id, step index)."""
    rows = session.scalars(
        select(StepBranch).join(Trial, StepBranch.trial_id == Trial.id)
        .where(Trial.job_id.in_(job_ids)).order_by(StepBranch.trial_id, StepBranch.step_index,
                                                   StepBranch.branch))
    out: dict[tuple[int, int], list[StepBranch]] = {}
    for b in rows:
        out.setdefault((b.trial_id, b.step_index), []).append(b)
    return out


def _skip_reason(step: Step | StepBranch) -> str | None:
    if step.status == "ok" and step.reward is not None and step.after_sha is not None:
        return None
    return step.stop_reason or ("unstable" if step.error else "not executed")


def build_tuples(session: Session, store: Store, settings: Settings, job_ids: list[int], *,
                 image_size: int, crop_side: int | None,
                 norm: str = "none") -> tuple[Tuples, DatasetStats]:
    """The tuples of these collect jobs' executed steps, and their statistics, preprocessed as
    the parent policy sees its pictures (``norm``: its ``TrainConfig.input_norm``)."""
    collect_jobs(session, job_ids)
    segs: list[np.ndarray] = []
    cands: list[np.ndarray] = []
    masks: list[np.ndarray] = []
    acts: list[np.ndarray] = []
    pacts: list[np.ndarray] = []
    rewards: list[float] = []
    explored: list[bool] = []
    tids: list[int] = []
    sids: list[int] = []
    covs: list[float] = []
    skipped: Counter[str] = Counter()
    branches = stored_branches(session, job_ids)
    n_branched = 0
    for step, trial_id, textured in stored_steps(session, job_ids):
        reason = _skip_reason(step)
        if reason is not None:
            skipped[reason] += 1
            continue
        rgb = read_png(store.step_path(step.before_sha))
        # The policy's own perception (worker.episodes.seeing); its coverage is not used here.
        # A textured picture was segmented against its cell's background model, which is not
        # stored: its mask comes back from the step's stored outline.
        full = float(rgb.shape[0] * rgb.shape[1])
        seen = perceive_outlined(rgb, step.outline, full_area_px=full,
                                 settings=PerceptionSettings.of(settings)) \
            if textured and step.outline else perceive(rgb, full_area_px=full,
                                                       settings=PerceptionSettings.of(settings))
        seg = seen.segmentation
        crop = crop_for(seg.mask, image_size, crop_side)
        grey, m, c = preprocess(seg.seg, seg.mask, seen.candidates.all, crop, norm=norm)
        executed = np.asarray(step.action_px, dtype=float).reshape(2, 2)
        noise = np.zeros(4) if step.noise_px is None else np.asarray(step.noise_px, dtype=float)
        chosen = crop.to_unit(executed - noise.reshape(2, 2)).ravel()
        tried = [(executed, float(step.reward),  # type: ignore[arg-type]  # see _skip_reason
                  float(step.coverage_after), step.noise_px is not None)]  # type: ignore[arg-type]
        for b in branches.get((trial_id, step.index), []):
            why = _skip_reason(b)
            if why is not None:
                skipped[f"branch {why}"] += 1
                continue
            tried.append((np.asarray(b.action_px, dtype=float).reshape(2, 2),
                          float(b.reward), float(b.coverage_after), True))  # type: ignore[arg-type]
            n_branched += 1
        for action, gain, cov, noisy in tried:
            segs.append(grey)
            masks.append(m)
            cands.append(c)
            acts.append(crop.to_unit(action).ravel())
            pacts.append(chosen)
            rewards.append(gain)
            covs.append(cov)
            explored.append(noisy)
            tids.append(trial_id)
            sids.append(step.id)
    stack = lambda xs: np.stack(xs)[:, None].astype(np.float32)  # noqa: E731
    if not rewards:
        raise ValueError(f"the collect jobs {job_ids} hold no executed steps yet")
    r = np.array(rewards, dtype=np.float32)
    e = np.array(explored, dtype=bool)
    data = Tuples(stack(segs), stack(cands), stack(masks), np.array(acts, dtype=np.float32),
                  np.array(pacts, dtype=np.float32), r, e, np.array(tids), np.array(sids),
                  np.array(covs, dtype=np.float32))
    mean = lambda x: round(float(x.mean()), 4) if len(x) else None  # noqa: E731
    stats = DatasetStats(jobs=list(job_ids), tuples=len(r), explored=int(e.sum()),
                         exploited=int((~e).sum()), branched=n_branched,
                         mean_reward=round(float(r.mean()), 4),
                         mean_reward_explored=mean(r[e]), mean_reward_exploited=mean(r[~e]),
                         share_explored=round(float(e.mean()), 4), skipped=dict(skipped))
    return data, stats


def split_by_trial(data: Tuples, val_fraction: float, seed: int) -> tuple[Tuples, Tuples]:
    """Held-out tuples by trial: a trial's operations fall on one side."""
    trials = np.unique(data.trial_ids)
    rng = np.random.default_rng(seed)
    n = max(1, int(round(val_fraction * len(trials)))) if len(trials) > 1 else 0
    held = set(rng.choice(trials, size=n, replace=False).tolist())
    is_val = np.array([t in held for t in data.trial_ids], dtype=bool)
    return data.subset(np.nonzero(~is_val)[0]), data.subset(np.nonzero(is_val)[0])


def state_groups(state_ids: np.ndarray) -> list[np.ndarray]:
    """The tuples of each state (a step and its branches), as ascending index arrays, states
    in ascending id order."""
    order = np.argsort(state_ids, kind="stable")
    cuts = np.nonzero(np.diff(state_ids[order]))[0] + 1
    return np.split(order, cuts) if len(order) else []


def with_anchors(data: Tuples, how: str, margin: float) -> Tuples:
    """Each tuple's imitation target for the actor. ``parent``: the pair the parent policy
    chose in that state (what it was taught, as it does it). ``best``: where the parent's own
    pair did not flatten the cloth (coverage after < 95%), the pair with the highest reward
    among those tried from that state (the step and its branches) if it beat the parent's by
    at least ``margin``; else the parent's pair (a pull that already succeeded is not
    "improved" by a branch that covers a little more). A state tried once has only the
    parent's pair, so ``best`` equals ``parent`` on data without branches."""
    anchor = data.policy_action.copy()
    if how == "best":
        own = ~data.explored
        for idx in state_groups(data.state_ids):
            mine = idx[own[idx]]
            if len(idx) < 2 or len(mine) == 0:
                continue
            if data.coverage_after[mine].max() >= SUCCESS_COVERAGE:  # it worked already
                continue
            top = idx[np.argmax(data.reward[idx])]
            if data.reward[top] >= data.reward[mine].max() + margin:
                anchor[idx] = data.action[top]
    elif how != "parent":
        raise ValueError(f"unknown anchor {how!r}: parent or best")
    data.anchor = anchor
    return data


def anchored_share(data: Tuples) -> float:
    """The share of states whose anchor is not the parent's own pair."""
    if data.anchor is None or not len(data):
        return 0.0
    moved = np.abs(data.anchor - data.policy_action).sum(1) > 1e-6
    states = np.unique(data.state_ids)
    return float(len(np.unique(data.state_ids[moved])) / len(states))
