"""One trial, against any Cell and Policy: act until 95% coverage or ``max_ops``, one
transition per operation; a picture that perception's confidence check cannot trust
(flatcell.vision.confidence) ends the trial as ``refused``, with the reason, before any act.

The loop yields transitions (observation, action, outcome, next observation, reward, the
cell's snapshot after the step); what consumes them decides where they go: the worker writes
Step rows, benches and reinforcement learning keep them in memory. An operation that could not
be carried out (unreachable, off the table) counts, and the policy tries again from the same
state; an unstable one ends the trial as failed.

Do no harm (beyond the paper, ``DoNoHarm``): a trial that keeps making the cloth worse is
stopped, as is one whose policy will not act because it expects every pair to lose coverage
(``NoSafeAction``); it ends ``stopped``, with the reason in words (``refusal``).
"""

from __future__ import annotations

import contextlib
import itertools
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
from flatcell.perception import Perception, PerceptionSettings, nothing_seen, perceive
from flatcell.policies import NoSafeAction, Policy
from flatcell.vision.segment import NoFabricError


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
        background = obs.background if self.background else None
        try:
            return perceive(obs.image, full_area_px=obs.full_area_px, settings=self.settings,
                            background=background,
                            last=None if last is None else last.segmentation)
        except NoFabricError as exc:  # nothing to act on: the trial is refused, not the job
            return nothing_seen(obs.image, str(exc), background=background is not None)


See = Callable[[Observation, Perception | None], Perception]


@dataclass(frozen=True)
class DoNoHarm:
    """When a trial is stopped for making the cloth worse: after ``losses_in_a_row``
    operations that each lost more than ``loss`` coverage, or one that left it more than
    ``below_start`` under the trial's first picture."""

    losses_in_a_row: int = 2
    loss: float = 0.02
    below_start: float = 0.10

    def verdict(self, start: float, coverages: list[float]) -> str | None:
        """Why to stop, given the coverage after each operation so far (None: go on)."""
        if not coverages:
            return None
        now = coverages[-1]
        if now < start - self.below_start:
            return (f"stopped: coverage {now:.2f} is more than {self.below_start:.2f} under "
                    f"the start's {start:.2f}")
        n = self.losses_in_a_row
        path = [start, *coverages][-(n + 1):]
        if len(path) == n + 1 and all(b < a - self.loss for a, b in itertools.pairwise(path)):
            return (f"stopped: {n} operations in a row lost coverage "
                    f"({' → '.join(f'{c:.2f}' for c in path)})")
        return None


def _nothing(*_: object) -> None:
    return None


class Episode:
    """A policy acting on a cell. ``seed`` and ``trial_index`` key the per-step random draws
    (the policy's and the exploration noise), so a resumed trial draws what it would have."""

    def __init__(self, cell: Cell, policy: Policy, *, seed: int, trial_index: int = 0,
                 max_ops: int = 10, see: See = Seeing(),
                 sigma_px: float = 0.0, fault: tuple[int | None, str] = (None, "nan"),
                 record_fps: float | None = None, check: Callable[[], None] = _nothing,
                 on_decision: Callable[[int, Observation, Perception, Action], None] = _nothing,
                 harm: DoNoHarm | None = None) -> None:
        fault_step, self.fault_kind = fault
        if fault_step is not None and not isinstance(cell, FaultDrills):
            raise InvalidInput(f"the {cell.kind} cell has no fault drills")
        self.cell, self.policy, self.see = cell, policy, see
        self.seed, self.trial_index, self.max_ops = seed, trial_index, max_ops
        self.sigma_px, self.fault_step, self.record_fps = sigma_px, fault_step, record_fps
        self.check, self.on_decision, self.harm = check, on_decision, harm
        # then done, failed (the cell became unstable), refused (the picture was not trusted)
        # or stopped (do no harm)
        self.status = "running"
        self.refusal: str | None = None  # why it was refused or stopped, in words

    def run(self, obs: Observation, *, start: int = 0) -> Iterator[Transition]:
        """Transitions from step ``start`` on, beginning at ``obs``; ``status`` says how it
        ended once the iterator is exhausted."""
        cell = self.cell
        seen = self.see(obs, None)
        first, after_each = seen.coverage, []  # a resumed trial judges harm from its resume
        for k in range(start, self.max_ops):
            # Never act on a picture that cannot be trusted, nor take its coverage for done.
            if seen.refusal is not None:
                self.status, self.refusal = "refused", seen.refusal
                return
            if seen.coverage >= SUCCESS_COVERAGE:
                break
            self.check()
            rng = np.random.default_rng([self.seed, self.trial_index, k])
            try:
                action = self.policy.act(seen, rng)
            except NoSafeAction as exc:
                self.status, self.refusal = "stopped", f"stopped: {exc}"
                return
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
                after_each.append(seen.coverage)
                why = None if self.harm is None or seen.coverage >= SUCCESS_COVERAGE \
                    else self.harm.verdict(first, after_each)
                if why is not None and seen.refusal is None:
                    self.status, self.refusal = "stopped", why
                    return
        if seen.refusal is not None:  # the last picture, too, is not taken for a result
            self.status, self.refusal = "refused", seen.refusal
            return
        self.status = "done"
