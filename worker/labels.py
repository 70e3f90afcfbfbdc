"""The execute-label job kind: a submitted label carried out on the simulated cell from its
image's stored start, one operation, so the demonstrator sees what the pull did and the label
keeps its measured reward.

The annotation service queues it at the urgent priority; an idle worker claims it first and a
busy one runs it between two operations of its own job (worker.runner.Worker.run_urgent).
"""

from __future__ import annotations

import numpy as np
from sqlalchemy import select

from flatcell.cell import Action
from flatcell.db.models import Annotation, Candidate, Job, LabelExecution, utcnow
from flatcell.episode import Episode
from flatcell.errors import InvalidInput
from flatcell.images import encode_png
from flatcell.jobs.params import ExecuteLabelParams
from flatcell.jobs.queue import set_progress
from flatcell.perception import Perception
from flatcell.policies import Policy
from worker.context import JobContext
from worker.episodes import seeing


class FixedPair(Policy):
    """The label's two points, whatever the cell shows."""

    def __init__(self, action: Action, name: str = "label") -> None:
        self.action, self.name, self.version = action, name, "1"

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        return self.action


def _result(row: LabelExecution) -> dict:
    return {"annotation_id": row.annotation_id, "status": row.status,
            "coverage_before": row.coverage_before, "coverage_after": row.coverage_after,
            "reward": row.reward, "stop_reason": row.stop_reason}


def run_execute_label(ctx: JobContext, job: Job, p: ExecuteLabelParams) -> dict:
    annotation_id = p.annotation_id
    with ctx.db.session(write=True) as s:
        row = s.scalar(select(LabelExecution).where(
            LabelExecution.annotation_id == annotation_id))
        ann = s.get(Annotation, annotation_id)
        if row is None or ann is None:
            raise InvalidInput(f"annotation {annotation_id} has no execution to run")
        if row.status in ("done", "failed"):
            return _result(row)  # a takeover after the work was stored
        image = ann.image
        if image.sim_seed is None or image.sim_fabric is None or image.sim_tier is None:
            raise InvalidInput(f"image {image.id} has no simulated start to execute from")
        # the picture the demonstrator labelled: its appearance set, drawn with its seed
        start = (image.sim_seed, image.sim_fabric, image.sim_tier,
                 (image.appearance or {}).get("set", "clean"), image.sim_shape or "square")
        left, right = (s.get(Candidate, ann.left_candidate_id),
                       s.get(Candidate, ann.right_candidate_id))
        assert left is not None and right is not None
        action = Action(left=(float(left.x), float(left.y)), right=(float(right.x), float(right.y)))
        row.status = "running"
    try:
        cell = ctx.cell()
        if cell.kind != "sim":
            raise InvalidInput(f"executing a label needs the simulated cell; this worker's is "
                               f"{cell.kind}")
        obs = cell.reset(*start)
        episode = Episode(cell, FixedPair(action), seed=start[0], max_ops=1, see=seeing(ctx),
                          check=ctx.check)
        transitions = list(episode.run(obs))
    except Exception as exc:
        with ctx.db.session(write=True) as s:
            failed = s.get(LabelExecution, row.id)
            assert failed is not None
            failed.status, failed.error = "failed", str(exc)[:2000]
            failed.finished_at = utcnow()
        raise
    with ctx.db.session(write=True) as s:
        done = s.get(LabelExecution, row.id)
        assert done is not None
        done.action_px = action.as_array().tolist()
        done.before_sha = ctx.store.put_step_png(encode_png(obs.image))
        done.coverage_before = seeing(ctx)(obs).coverage
        if transitions:
            t = transitions[0]
            done.stop_reason = t.outcome.stop_reason
            done.error = t.outcome.error
            if t.next_observation is not None and t.next_seen is not None:
                done.after_sha = ctx.store.put_step_png(encode_png(t.next_observation.image))
                done.coverage_after = t.next_seen.coverage
                done.reward = t.reward
        else:  # already flat: nothing to do
            done.stop_reason, done.coverage_after, done.reward = "flat", done.coverage_before, 0.0
        done.status = "done"
        done.finished_at = utcnow()
        set_progress(s, job.id, 1)
        return _result(done)
