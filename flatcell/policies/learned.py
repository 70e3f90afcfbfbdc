"""A trained PN + AN checkpoint as a Policy.

Two ways to turn the networks into a decision (``decision``):

- ``an`` (the paper): PN → I_grasp*, AN → a = [x_l, y_l, x_r, y_r]; with ``snap`` each point
  goes to the nearest candidate of its arm's side, so the action is always one a demonstrator
  could have picked. Without it the AN's points are used as they are, except that a point off
  the fabric mask is snapped (a pad never presses the bare table).
- ``pn`` (the authors' code's fallback): threshold I_grasp* near its maximum on each side of
  the centre line, take the largest component there, and snap its centre to a candidate.
- ``critic`` (beyond the paper; RL checkpoints, which carry their critic): the critic scores
  the AN's snapped pair, the PN-map pair and the ``top_k`` candidate pairs the PN map rates
  highest (sum of both points' map values), and the best-scored pair is executed.

Beyond the paper, ``avoid_repeats``: when the last operation left the coverage almost unchanged
(``min_gain``), that pair is remembered as failed for the rest of the trial, and a decision
that would pick (nearly) the same pair again takes the best pair of the PN map that is not
near a failed one. A deterministic policy otherwise repeats a failed pull until the trial ends.

``tta``: the networks see the image and its three flips in one batch; the maps and actions are
flipped back and averaged (a steadier decision; rl@5's takes 38 ms instead of 14 on one CPU
thread). With a critic, its Q of each pair is the mean over the four flips too (the pair
flipped with the picture): a picture and its mirror image then get nearly the same Q for each
pair, mirrored (exactly, but for the crop's and the candidate grid's pixel rounding), and the
choice among near-equal pairs hinges less on a pixel of the picture.

Beyond the paper, ``pairs``: ``sides`` (the paper's: the left arm's point left of the centre
line, the right arm's right of it) or ``any``: two grid points anywhere on the fabric (the
centre band included), at least three grid spacings apart, the arms assigned without crossing
(the left arm takes the point further left in the image; the cell refuses a point an arm cannot
reach). The paper's future work, to be compared, not a replacement until it wins.

Beyond the paper, ``guard`` (do no harm; policies with a critic): a pair whose pessimistic Q
is below ``GUARD_Q`` (the critic expects it to lose coverage) is not executed; the critic's
best pair among four times as many is taken instead, and when none is expected to keep the
cloth, the policy raises ``NoSafeAction`` and the episode stops the trial.

Beyond the paper, ``wrinkle`` (policies with a critic, ``decision=critic``): the wrinkle
baseline's pair (``flatcell.policies.wrinkle``: across the largest ridge of the shading) is one
more pair the critic scores. The networks were trained on the square; on a cut piece whose
picture they have not learnt, the pair a detector reads off the picture as it is stays in the
running, and the critic decides.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import torch

from flatcell.cell import Action
from flatcell.jobs.params import decision_fault, needing_a_critic
from flatcell.learning.critic import load_critic
from flatcell.learning.crop import Crop
from flatcell.learning.data import crop_for, flip_images, flip_points, preprocess
from flatcell.learning.train import checkpoint_blob, load_checkpoint
from flatcell.perception import Perception
from flatcell.policies import NoSafeAction, Policy
from flatcell.policies.wrinkle import WrinkleBaseline
from flatcell.vision.candidates import grid_candidates, nearest

Decision = Literal["an", "pn", "critic"]
Pairs = Literal["sides", "any"]
GUARD_Q = -0.05  # a pessimistic Q (normalised reward) below this: expected to lose coverage
ANY_MIN_SPACINGS = 3  # two points anywhere: at least this many grid spacings apart
TTA_FLIPS = (torch.tensor([False, True, False, True]), torch.tensor([False, False, True, True]))


@dataclass(frozen=True)
class Prediction:
    action_px: np.ndarray | None  # the AN's raw [x_l, y_l, x_r, y_r] in source pixels
    pn_map: np.ndarray  # I_grasp* at the network's size
    crop: Crop
    state: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None  # seg, grasp, mask


class LearnedPolicy(Policy):
    def __init__(self, checkpoint: Path, *, name: str = "learned", version: str = "0",
                 decision: Decision | None = None, snap: bool | None = None,
                 avoid_repeats: bool | None = None, tta: bool | None = None,
                 top_k: int | None = None, pairs: Pairs | None = None,
                 guard: bool | None = None, wrinkle: bool | None = None,
                 min_gain: float = 0.005,
                 repeat_px: float = 12.0, device: str = "cpu") -> None:
        """Options left as None take the checkpoint's own (a shipped policy's), else the
        paper's decision (AN, snapped) with repeats avoided."""
        self.name = name
        self.version = version
        self.device = device
        blob = checkpoint_blob(checkpoint, device,  # read once: networks, options, critic
                               name=None if name == "learned" else name)
        self.pn, self.an, self.cfg, own = load_checkpoint(blob, device)
        self.decision: Decision = decision or own.get("decision", "an")
        self.snap = own.get("snap", True) if snap is None else snap
        self.avoid_repeats = own.get("avoid_repeats", True) if avoid_repeats is None \
            else avoid_repeats
        self.tta = own.get("tta", False) if tta is None else tta
        self.top_k = own.get("top_k", 8) if top_k is None else top_k
        self.critic = load_critic(blob, device)
        self.pairs: Pairs = own.get("pairs", "sides") if pairs is None else pairs
        self.guard = own.get("guard", False) if guard is None else guard
        self.wrinkle = own.get("wrinkle", False) if wrinkle is None else wrinkle
        chosen = {"decision": self.decision, "guard": self.guard, "wrinkle": self.wrinkle}
        needs = needing_a_critic(chosen)
        if needs and self.critic is None:
            raise ValueError(f"{name} has no critic (only RL policies do): {needs[0]} "
                             f"needs one")
        if fault := decision_fault(chosen):
            raise ValueError(fault)
        self._detector = WrinkleBaseline()
        self.min_gain = min_gain
        self.repeat_px = repeat_px
        # Module.to takes memory_format; torch's overloads do not list it.
        self.pn = self.pn.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.an = self.an.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.reset()

    def reset(self) -> None:
        self._failed: list[np.ndarray] = []
        self._last: tuple[np.ndarray, float] | None = None

    @torch.inference_mode()
    def predict(self, seen: Perception, *, action: bool = True) -> Prediction:
        """PN's map and, unless ``action`` is False (the PN-map decision needs none), AN's a."""
        seg = seen.segmentation
        crop = crop_for(seg.mask, self.cfg.image_size, self.cfg.crop_side)
        grey, mask, cands = preprocess(seg.seg, seg.mask, seen.candidates.all, crop,
                                       norm=self.cfg.input_norm)
        t = lambda a: torch.from_numpy(a)[None, None].to(  # noqa: E731
            self.device, memory_format=torch.channels_last)
        x, c, m = t(grey), t(cands), t(mask)
        h, v = TTA_FLIPS
        if self.tta:  # the four flips in one batch, each answer flipped back, then averaged
            x, c, m = (flip_images(z.expand(4, -1, -1, -1), h, v) for z in (x, c, m))
        grasp = self.pn(x, c)
        a_px = None
        if action:
            a = self.an(x, grasp, m)
            a = flip_points(a, h, v).mean(0, keepdim=True) if self.tta else a
            a_px = crop.from_unit(a[0].cpu().numpy().astype(float).reshape(2, 2)).ravel()
        if self.tta:
            x, m = x[:1], m[:1]
            grasp = flip_images(grasp, h, v).mean(0, keepdim=True)
        return Prediction(action_px=a_px, pn_map=grasp[0, 0].cpu().numpy(), crop=crop,
                          state=(x, grasp, m))

    def _pn_scores(self, pred: Prediction, points: np.ndarray) -> np.ndarray:
        """I_grasp* at each candidate (the 3×3 maximum around its network pixel)."""
        peak = cv2.dilate(pred.pn_map, np.ones((3, 3), np.uint8))
        p = np.rint(pred.crop.to_net(points)).astype(int).clip(0, pred.pn_map.shape[0] - 1)
        return peak[p[:, 1], p[:, 0]]

    def _pn_point(self, pred: Prediction, points: np.ndarray, centre_x_net: float,
                  left: bool, near_max: float = 0.7) -> np.ndarray:
        """The authors' fallback on one side: the largest component above near_max × max."""
        m = pred.pn_map.copy()
        cols = np.arange(m.shape[1])
        m[:, cols >= centre_x_net if left else cols <= centre_x_net] = 0.0
        if m.max() <= 0:
            return points[int(np.argmax(self._pn_scores(pred, points)))]
        _, labels, stats, _ = cv2.connectedComponentsWithStats(
            (m >= near_max * m.max()).astype(np.uint8), connectivity=8)
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        ys, xs = np.nonzero(labels == best)
        w = m[ys, xs]
        centre = pred.crop.to_source(np.array([(xs * w).sum(), (ys * w).sum()]) / w.sum())
        return nearest(points, centre)

    def _pn_pair(self, seen: Perception, pred: Prediction) -> np.ndarray:
        if self.pairs == "any":
            best = self._top_any(seen, pred, 1, skip_failed=False)
            if best:
                return best[0]
        c = seen.candidates
        mid = float(pred.crop.to_net(np.array([c.center_x, 0.0]))[0])
        return np.concatenate([self._pn_point(pred, c.left, mid, True),
                               self._pn_point(pred, c.right, mid, False)]).astype(float)

    @staticmethod
    def _spacing(seen: Perception) -> int:
        """The candidate grid's spacing (12 px, the default grid's, where it is not known)."""
        return seen.candidates.spacing_px or 12

    def _anywhere(self, seen: Perception) -> np.ndarray:
        """Every grid point on the fabric, the centre band's too (``pairs=any``)."""
        return grid_candidates(seen.segmentation.mask, seen.candidates.center_x,
                               spacing_px=self._spacing(seen), band_px=0).all

    @staticmethod
    def _arms_for(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Two points as [x_l, y_l, x_r, y_r], the arms not crossing: the left arm takes the
        point further left in the image."""
        a, b = (p, q) if (p[0], p[1]) <= (q[0], q[1]) else (q, p)
        return np.concatenate([a, b]).astype(float)

    def _top_any(self, seen: Perception, pred: Prediction, k: int, *,
                 skip_failed: bool = True) -> list[np.ndarray]:
        """The k pairs anywhere of highest PN-map value (both points' sum), best first."""
        pts = self._anywhere(seen)
        if len(pts) < 2:
            return []
        s = self._pn_scores(pred, pts)
        far = np.linalg.norm(pts[:, None] - pts[None], axis=2) \
            >= ANY_MIN_SPACINGS * self._spacing(seen)
        valid = np.triu(far, 1)
        total = np.where(valid, s[:, None] + s[None, :], -np.inf)
        out: list[np.ndarray] = []
        for flat in np.argsort(-total, axis=None):
            i, j = np.unravel_index(flat, total.shape)
            if not valid[i, j]:
                break
            a = self._arms_for(pts[i], pts[j])
            if not (skip_failed and self._is_failed(a)):
                out.append(a)
                if len(out) == k:
                    break
        return out

    def _top_pairs(self, seen: Perception, pred: Prediction, k: int) -> list[np.ndarray]:
        """The k candidate pairs of highest PN-map value (both points' sum), best first, none
        near a failed pair."""
        if self.pairs == "any":
            return self._top_any(seen, pred, k)
        c = seen.candidates
        sl, sr = self._pn_scores(pred, c.left), self._pn_scores(pred, c.right)
        out: list[np.ndarray] = []
        for flat in np.argsort(-(sl[:, None] + sr[None, :]), axis=None):
            i, j = np.unravel_index(flat, (len(sl), len(sr)))
            a = np.concatenate([c.left[i], c.right[j]]).astype(float)
            if not self._is_failed(a):
                out.append(a)
                if len(out) == k:
                    break
        return out

    @torch.inference_mode()
    def critic_choice(self, seen: Perception, pred: Prediction) -> tuple[np.ndarray, np.ndarray,
                                                                          list[np.ndarray]]:
        """The critic's pick among the AN's pair, the PN-map pair and the top-k pairs: (pair,
        each candidate's pessimistic Q, the candidates). With ``guard``, a best Q that expects
        a loss widens the search to four times as many pairs, then raises NoSafeAction."""
        pairs = [p for p in self._own_pairs(seen, pred) if not self._is_failed(p)] \
            + self._top_pairs(seen, pred, self.top_k)
        if not pairs:  # every pair has failed: the AN's, as the paper would
            pairs = [self._snapped(seen, pred)]
        q = self.q_values(pred, pairs)
        if self.guard and q.max() < GUARD_Q:
            wider = [p for p in self._top_pairs(seen, pred, 4 * self.top_k)
                     if not any(np.array_equal(p, o) for o in pairs)]
            if wider:
                pairs, q = pairs + wider, np.concatenate([q, self.q_values(pred, wider)])
            if q.max() < GUARD_Q:
                raise NoSafeAction(
                    f"the critic expects each of {len(pairs)} pairs to lose coverage (best "
                    f"Q {q.max():+.3f}, the guard's limit {GUARD_Q:+.2f}): not acting")
        return pairs[int(np.argmax(q))], q, pairs

    def _own_pairs(self, seen: Perception, pred: Prediction) -> list[np.ndarray]:
        """The pairs the critic always scores: the AN's, the PN map's and, with ``wrinkle``,
        the wrinkle baseline's."""
        own = [self._snapped(seen, pred), self._pn_pair(seen, pred)]
        return [*own, self.wrinkle_pair(seen)] if self.wrinkle else own

    def wrinkle_pair(self, seen: Perception) -> np.ndarray:
        """The wrinkle baseline's pair as [x_l, y_l, x_r, y_r] (its points are candidates of
        the paper's split, which ``pairs=any`` also allows)."""
        a = self._detector.act(seen, np.random.default_rng(0))
        return np.array([*a.left, *a.right], dtype=float)

    @torch.inference_mode()
    def q_values(self, pred: Prediction, pairs: list[np.ndarray]) -> np.ndarray:
        """The critic's pessimistic Q of each pair ([x_l, y_l, x_r, y_r] source px); with
        ``tta``, its mean over the four flips of the picture and the pair."""
        assert self.critic is not None and pred.state is not None
        units = torch.from_numpy(np.stack([pred.crop.to_unit(p.reshape(2, 2)).ravel()
                                           for p in pairs])).float().to(self.device)
        if not self.tta:
            return self.critic.rank_actions(*pred.state, units).cpu().numpy()
        qs = []
        for h, v in zip(*TTA_FLIPS, strict=True):
            hs, vs = h.reshape(1), v.reshape(1)
            seg, grasp, mask = (flip_images(z, hs, vs) for z in pred.state)
            qs.append(self.critic.rank_actions(seg, grasp, mask, flip_points(
                units, hs.expand(len(units)), vs.expand(len(units)))))
        return torch.stack(qs).mean(0).cpu().numpy()

    def candidate_pairs(self, seen: Perception, k: int) -> list[np.ndarray]:
        """The pairs the critic's decision chooses among, the AN's and the PN map's first (and
        the wrinkle baseline's, with ``wrinkle``), then the map's best, without repeats: what
        collect branches try (`worker.branches`)."""
        pred = self.predict(seen)
        out: list[np.ndarray] = []
        for p in [*self._own_pairs(seen, pred), *self._top_pairs(seen, pred, k)]:
            if not any(np.array_equal(p, q) for q in out):
                out.append(p)
        return out

    def _snapped(self, seen: Perception, pred: Prediction) -> np.ndarray:
        assert pred.action_px is not None
        a = pred.action_px.copy()
        if self.pairs == "any":
            pts = self._anywhere(seen)
            return self._arms_for(nearest(pts, a[:2]), nearest(pts, a[2:]))
        c = seen.candidates
        for side, points in ((slice(0, 2), c.left), (slice(2, 4), c.right)):
            a[side] = nearest(points, a[side])
        return a

    def _decide(self, seen: Perception, pred: Prediction) -> np.ndarray:
        c = seen.candidates
        if self.decision == "pn":
            return self._pn_pair(seen, pred)
        if self.decision == "critic":
            return self.critic_choice(seen, pred)[0]
        assert pred.action_px is not None
        if self.pairs == "any":
            return self._snapped(seen, pred)
        a = pred.action_px.copy()
        mask = seen.segmentation.mask
        for side, points in ((slice(0, 2), c.left), (slice(2, 4), c.right)):
            x, y = np.clip(np.rint(a[side]), 0, np.array(mask.shape[::-1]) - 1).astype(int)
            if self.snap or not mask[y, x]:  # unsnapped points still never press bare table
                a[side] = nearest(points, a[side])
        return a

    def _is_failed(self, a: np.ndarray) -> bool:
        return any(np.linalg.norm(a[:2] - f[:2]) <= self.repeat_px
                   and np.linalg.norm(a[2:] - f[2:]) <= self.repeat_px for f in self._failed)

    def _next_best(self, seen: Perception, pred: Prediction) -> np.ndarray | None:
        """The best candidate pair by the PN map (sum of both points') not near a failed pair."""
        best = self._top_pairs(seen, pred, 1)
        return best[0] if best else None

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        pred = self.predict(seen, action=self.decision != "pn" or self.guard)
        self.last_map = pred.crop.to_source_map(pred.pn_map, seen.segmentation.mask.shape)
        if self.avoid_repeats and self._last is not None \
                and seen.coverage - self._last[1] < self.min_gain:
            self._failed.append(self._last[0])  # before deciding: the critic skips failed pairs
        a = self._decide(seen, pred)
        if self.avoid_repeats and self._is_failed(a):
            alternative = self._next_best(seen, pred)
            a = a if alternative is None else alternative  # None: every pair has failed
        if self.guard and self.q_values(pred, [a])[0] < GUARD_Q:
            a = self.critic_choice(seen, pred)[0]  # or NoSafeAction: nothing is safe
        if self.avoid_repeats:
            self._last = (a, seen.coverage)
        return Action.from_array(a)
