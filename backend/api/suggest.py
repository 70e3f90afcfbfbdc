"""Pre-annotation in the API process: the suggester policy's pair for a leased image.

The policy (``FLATCELL_SUGGESTER``, a learned/NAME@VERSION) is loaded once, on first use or in
the background at start-up; a decision costs 10–50 ms on a CPU, so each image's pair is cached
and computed while the page prefetches the image (the routes are sync: FastAPI runs them in
its thread pool, never on the event loop). A suggester that cannot load or decide is logged
and the page simply shows no suggestion.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from backend.api.caches import LRU
from backend.api.schemas import CandidatePublic, SuggestionPublic
from flatcell.config import Settings
from flatcell.db.session import Database
from flatcell.images import read_png
from flatcell.jobs.params import LEARNED_PREFIX
from flatcell.perception import PerceptionSettings, perceive, perceive_outlined
from flatcell.policies.registry import load_policy
from flatcell.storage import Store

log = logging.getLogger("flatcell.suggest")


@dataclass(frozen=True)
class ImageRef:
    """What a suggestion needs of an image row, taken before its session ends."""

    id: int
    sha256: str
    full_area_px: int
    # A textured render's mask as perceived at ingest, against a background model that is not
    # stored with it (None: perceive the picture again, white on black).
    outline: list | None = None


class Suggester:
    def __init__(self, settings: Settings, db: Database, store: Store) -> None:
        self.name = settings.suggester.strip()
        self.settings, self.db, self.store = settings, db, store
        self._policy: Any = None
        self._failed: str | None = None
        self._lock = threading.Lock()
        self._cache = LRU[int, SuggestionPublic | None](maxsize=4096)

    @property
    def enabled(self) -> bool:
        return bool(self.name) and self._failed is None

    def warm(self) -> None:
        """Load the policy in a background thread (the first suggestion needs no wait)."""
        if self.enabled:
            threading.Thread(target=self._load, name="suggester-warm", daemon=True).start()

    def _load(self) -> Any:
        with self._lock:
            if self._policy is not None or self._failed is not None:
                return self._policy
            try:
                if not self.name.startswith(LEARNED_PREFIX):
                    raise ValueError("the suggester must be a learned/NAME@VERSION policy")
                # No memory across images: each suggestion is the policy's first decision.
                self._policy = load_policy(self.name, db=self.db, store=self.store,
                                           settings=self.settings,
                                           overrides={"avoid_repeats": False})
            except Exception as exc:  # noqa: BLE001 - logged once; labelling goes on without
                self._failed = f"{type(exc).__name__}: {exc}"
                log.error("suggester %s disabled: %s", self.name, self._failed)
            return self._policy

    def suggest(self, image: ImageRef, candidates: list[CandidatePublic]
                ) -> SuggestionPublic | None:
        if not self.enabled:
            return None
        return self._cache.get_or_load(image.id, lambda: self._decide(image, candidates))

    def _decide(self, image: ImageRef, candidates: list[CandidatePublic]
                ) -> SuggestionPublic | None:
        policy = self._load()
        if policy is None:
            return None
        try:
            rgb = read_png(self.store.image_path(image.sha256))
            settings = PerceptionSettings.of(self.settings)
            seen = perceive_outlined(rgb, image.outline, full_area_px=image.full_area_px,
                                     settings=settings) if image.outline else \
                perceive(rgb, full_area_px=image.full_area_px, settings=settings)
            with self._lock:  # one decision at a time: torch's threads are the CPU's
                action = policy.act(seen, np.random.default_rng(image.id))
        except Exception:
            log.exception("no suggestion for image %s", image.id)
            return None
        ids = []
        for side, (x, y) in (("left", action.left), ("right", action.right)):
            pool = [c for c in candidates if c.side == side]
            if not pool:
                return None
            best = min(pool, key=lambda c: (c.x - x) ** 2 + (c.y - y) ** 2)
            ids.append(best.id)
        return SuggestionPublic(policy=self.name, left_candidate_id=ids[0],
                                right_candidate_id=ids[1])
