"""Small per-process caches for what the labelling loop reads on every request.

Candidates never change after ingest, so caching them is exact. Keys are cached for a few
seconds, so a revoked key stops working within ``KEY_TTL_S``.
"""

from __future__ import annotations

import enum
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

K = TypeVar("K")
V = TypeVar("V")

KEY_TTL_S = 5.0


class Missing(enum.Enum):
    """No fresh entry (a cached value may itself be None: an unknown key)."""

    MISSING = "missing"


MISSING = Missing.MISSING


class LRU(Generic[K, V]):
    """A thread-safe LRU map with an optional time to live."""

    def __init__(self, maxsize: int, ttl_s: float | None = None) -> None:
        self._data: OrderedDict[K, tuple[float, V]] = OrderedDict()
        self._lock = threading.Lock()
        self.maxsize = maxsize
        self.ttl_s = ttl_s

    def peek(self, key: K) -> V | Missing:
        """The cached value if there is a fresh one, else MISSING; never loads (so it may run
        on the event loop: it takes the lock only for a dictionary look-up)."""
        now = time.monotonic()
        with self._lock:
            hit = self._data.get(key)
            if hit is not None and (self.ttl_s is None or now - hit[0] < self.ttl_s):
                self._data.move_to_end(key)
                return hit[1]
        return MISSING

    def get_or_load(self, key: K, load: Callable[[], V]) -> V:
        now = time.monotonic()
        hit = self.peek(key)
        if not isinstance(hit, Missing):
            return hit
        value = load()
        with self._lock:
            self._data[key] = (now, value)
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
