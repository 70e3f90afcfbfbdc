"""One trial, against any Cell and Policy: act until 95% coverage or ``max_ops``, one
transition per operation; a picture that perception's confidence check cannot trust
(flatcell.vision.confidence) ends the trial as ``refused``, with the reason, before any act.

The loop yields transitions (observation, action, outcome, next observation, reward, the
cell's snapshot after the step); what consumes them decides where they go: the worker writes
Step rows, benches and reinforcement learning keep them in memory. An operation that could not
be carried out (unreachable, off the table) counts, and the policy tries again from the same
state; an unstable one ends the trial as failed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from flatcell.calibration import OffTable
from flatcell.cell import (
    SUCCESS_COVERAGE,
    Action,
    Cell,
    FaultDrills,
    Observation,
    Outcome,
    Recording,
    Records,
    Snapshots,
    reward,
)
from flatcell.errors import InvalidInput
from flatcell.perception import Perception, PerceptionSettings, perceive
from flatcell.policies import Policy


@dataclass(frozen=True)
class Transition:
    index: int  # the operation's number in the trial, from 0
    observation: Observation  # before
    seen: Perception  # before
    action: Action  # as executed (with exploration noise), located on the table when possible
    noise_px: np.ndarray | None
    outcome: Outcome
    next_observation: Observation | None  # None when the operation was not carried out
    next_seen: Perception | None
    reward: float | None
    snapshot: bytes | None  # the cell's state after the step (cells with Snapshots)
    recording: Recording | None  # its 3-D record (cells with Records, when asked)

    @property
    def ok(self) -> bool:
        return self.outcome.ok


@dataclass(frozen=True)
class Seeing:
    """How observations become perceptions: perception's settings (the labelling page's
    candidate grid among them), and whether to segment against the cell's background model
    when it has one (``background=False``: the paper's white-on-black pipeline always)."""

    settings: PerceptionSettings = field(default_factory=PerceptionSettings)
    background: bool = True

    def __call__(self, obs: Observation, last: Perception | None = None) -> Perception:
        return perceive(obs.image, full_area_px=obs.full_area_px, settings=self.settings,
                        background=obs.background if self.background else None,
                        last=None if last is None else last.segmentation)


See = Callable[[Observation, Perception | None], Perception]


def _nothing(*_: object) -> None:
    return None


class Episode:
    """A policy acting on a cell. ``seed`` and ``trial_index`` key the per-step random draws
    (the policy's and the exploration noise), so a resumed trial draws what it would have."""

    def __init__(self, cell: Cell, policy: Policy, *, seed: int, trial_index: int = 0,
                 max_ops: int = 10, see: See = Seeing(),
                 sigma_px: float = 0.0, fault: tuple[int | None, str] = (None, "nan"),
                 record_fps: float | None = None, check: Callable[[], None] = _nothing,
                 on_decision: Callable[[int, Observation, Perception, Action], None] = _nothing
                 ) -> None:
        fault_step, self.fault_kind = fault
        if fault_step is not None and not isinstance(cell, FaultDrills):
            raise InvalidInput(f"the {cell.kind} cell has no fault drills")
        self.cell, self.policy, self.see = cell, policy, see
        self.seed, self.trial_index, self.max_ops = seed, trial_index, max_ops
        self.sigma_px, self.fault_step, self.record_fps = sigma_px, fault_step, record_fps
        self.check, self.on_decision = check, on_decision
        self.status = "running"  # then done, failed (the cell became unstable) or refused
        self.refusal: str | None = None  # why the picture could not be trusted (refused)

    def run(self, obs: Observation, *, start: int = 0) -> Iterator[Transition]:
        """Transitions from step ``start`` on, beginning at ``obs``; ``status`` says how it
        ended once the iterator is exhausted."""
        cell = self.cell
        seen = self.see(obs, None)
        for k in range(start, self.max_ops):
            # Never act on a picture that cannot be trusted, nor take its coverage for done.
            if seen.refusal is not None:
                self.status, self.refusal = "refused", seen.refusal
                return
            if seen.coverage >= SUCCESS_COVERAGE:
                break
            self.check()
            rng = np.random.default_rng([self.seed, self.trial_index, k])
            action = self.policy.act(seen, rng)
            noise = None
            if self.sigma_px > 0:
                noise = rng.normal(0.0, self.sigma_px, size=4)
                lim = float(obs.image.shape[0] - 1)
                action = Action.from_array(np.clip(action.as_array() + noise, 0.0, lim))
            with contextlib.suppress(OffTable):  # the cell reports it as off_table
                action = action.located(obs.calibration)
            if self.fault_step == k:
                cell.inject_fault(self.fault_kind)  # type: ignore[attr-defined]
            self.on_decision(k, obs, seen, action)
            records = self.record_fps is not None and isinstance(cell, Records)
            if records:
                cell.start_recording(self.record_fps)  # type: ignore[attr-defined]
            try:
                outcome = cell.execute(action)
            finally:
                recording = cell.stop_recording() if records else None  # type: ignore[attr-defined]
            after = after_seen = gain = None
            if outcome.ok:
                after = cell.observe()
                after_seen = self.see(after, seen)
                gain = reward(seen.coverage, after_seen.coverage)
            unstable = outcome.stop_reason == "unstable"
            snap = cell.snapshot() if isinstance(cell, Snapshots) and not unstable else None
            yield Transition(index=k, observation=obs, seen=seen, action=action, noise_px=noise,
                             outcome=outcome, next_observation=after, next_seen=after_seen,
                             reward=gain, snapshot=snap, recording=recording)
            if unstable:
                self.status = "failed"
                return
            if after is not None and after_seen is not None:
                obs, seen = after, after_seen
        if seen.refusal is not None:  # the last picture, too, is not taken for a result
            self.status, self.refusal = "refused", seen.refusal
            return
        self.status = "done"
