"""20 simulated labellers doing next → submit against the real server on 127.0.0.1.

Reports round-trip p50/p95 per request and labels per second, and the API process's CPU time
per label (its own user + system time, what the server did: far steadier than the latencies
on a machine busy with other work), then checks the database: every acknowledged label stored
exactly once, no image labelled more often than allowed.
"""

from __future__ import annotations

import asyncio
import os
import random
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from sqlalchemy import func, select

from bench.server import api_server, last_lines
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import Annotation, Image
from flatcell.db.session import Database
from flatcell.images import encode_png
from flatcell.ingest import ingest
from flatcell.storage import Store
from flatcell.synth import synth_fabric


async def _labeller(base: str, key: str, rounds: int, think_s: float, seed: int,
                    rtts: list[float], acked: list[int]) -> None:
    rng = random.Random(seed)
    async with httpx.AsyncClient(base_url=base, headers={"X-API-Key": key}, timeout=30) as c:
        (await c.get("/api/auth/me")).raise_for_status()  # warm-up: connection, key cache
        # People do not start in the same millisecond: spread the first requests.
        await asyncio.sleep(rng.uniform(0, think_s))
        for _ in range(rounds):
            t0 = time.perf_counter()
            r = await c.post("/api/annotation/next", json={"exclude": []})
            rtts.append(time.perf_counter() - t0)
            r.raise_for_status()
            task = r.json()["task"]
            if task is None:
                return
            cands = task["image"]["candidates"]
            left = rng.choice([x["id"] for x in cands if x["side"] == "left"])
            right = rng.choice([x["id"] for x in cands if x["side"] == "right"])
            if think_s:
                await asyncio.sleep(rng.uniform(0.5, 1.5) * think_s)
            t0 = time.perf_counter()
            r = await c.post("/api/annotation/submit", json={
                "lease_token": task["lease_token"], "left_candidate_id": left,
                "right_candidate_id": right, "lead_time_s": think_s})
            rtts.append(time.perf_counter() - t0)
            r.raise_for_status()
            acked.append(r.json()["id"])


async def _health_floor(base: str, clients: int, rounds: int) -> dict[str, Any]:
    """The same closed loop on /api/health: what this harness and server reach doing nothing."""
    rtts: list[float] = []

    async def one() -> None:
        async with httpx.AsyncClient(base_url=base, timeout=30) as c:
            for _ in range(rounds * 2):
                t0 = time.perf_counter()
                (await c.get("/api/health")).raise_for_status()
                rtts.append(time.perf_counter() - t0)

    t0 = time.perf_counter()
    await asyncio.gather(*[one() for _ in range(clients)])
    wall = time.perf_counter() - t0
    ms = np.array(rtts) * 1000
    return {"requests_per_s": round(len(rtts) / wall, 1),
            "p50_ms": round(float(np.percentile(ms, 50)), 2),
            "p95_ms": round(float(np.percentile(ms, 95)), 2)}


async def _load(base: str, keys: list[str], rounds: int, think_s: float) -> dict[str, Any]:
    rtts: list[float] = []
    acked: list[int] = []
    t0 = time.perf_counter()
    await asyncio.gather(*[_labeller(base, k, rounds, think_s, i, rtts, acked)
                           for i, k in enumerate(keys)])
    wall = time.perf_counter() - t0
    ms = np.array(rtts) * 1000
    return {"requests": len(rtts), "labels": len(acked), "wall_s": round(wall, 2),
            "labels_per_s": round(len(acked) / wall, 1),
            "p50_ms": round(float(np.percentile(ms, 50)), 2),
            "p95_ms": round(float(np.percentile(ms, 95)), 2),
            "max_ms": round(float(ms.max()), 2), "_acked": acked}


THINK_S = 0.5


def cpu_s(pid: int) -> float | None:
    """A process's user + system CPU seconds so far (Linux), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _phase(pid: int, run: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A load phase's figures and the API's CPU milliseconds per label it acknowledged."""
    before = cpu_s(pid)
    out = run()
    after = cpu_s(pid)
    labels = len(out["_acked"])
    out["api_cpu_ms_per_label"] = (round((after - before) * 1000 / labels, 2)
                                   if before is not None and after is not None and labels
                                   else None)
    return out


def run(quick: bool = False) -> dict[str, Any]:
    """20 labellers, 15 rounds (labels) each per phase; ``quick`` (a smoke run): 10 labellers,
    2 rounds."""
    labellers = 10 if quick else 20
    rounds = 2 if quick else 15
    n_images = labellers * rounds * 2 + 10  # two phases, each labels every image at most once
    with tempfile.TemporaryDirectory(prefix="flatcell-bench-") as tmp:
        data = Path(tmp)
        settings = Settings(data_dir=data, _env_file=None)
        upgrade(settings.database_url)
        db = Database(settings)
        store = Store(data)
        with db.session(write=True) as s:
            for i in range(n_images):
                ingest(s, store, encode_png(synth_fabric(i).image), settings, source="synthetic")
            keys = [create_key(s, f"labeller-{i}", "demonstrator")[1] for i in range(labellers)]
        with api_server(data) as (base, proc):
            try:
                # Closed loop: each labeller fires its next request as soon as the last returns.
                floor = asyncio.run(_health_floor(base, labellers, rounds))
                closed = _phase(proc.pid, lambda: asyncio.run(
                    _load(base, keys, rounds, think_s=0.0)))
                # Paced: a labeller looks at each image for 0.5 s ± 50% before clicking, about
                # twice as fast as a practised person: 20 people at their very fastest.
                paced = _phase(proc.pid, lambda: asyncio.run(
                    _load(base, keys, rounds, think_s=THINK_S)))
            except httpx.HTTPStatusError as exc:
                raise RuntimeError(f"{exc}\n{last_lines(data / 'api.log')}") from None
        acked = closed.pop("_acked") + paced.pop("_acked")
        with db.session() as s:
            stored = s.scalar(select(func.count(Annotation.id))) or 0
            distinct = s.scalar(select(func.count(func.distinct(Annotation.id)))
                                .where(Annotation.id.in_(acked))) or 0
            per_image = s.execute(select(Annotation.image_id, func.count())
                                  .group_by(Annotation.image_id)).all()
            images = s.scalar(select(func.count(Image.id)))
        db.dispose()
    return {
        "bench": "annotate", "labellers": labellers, "rounds": rounds, "images": images,
        "health_closed_loop_baseline": floor, "closed_loop": closed,
        "paced": {"think_s": THINK_S, **paced},
        "acknowledged": len(acked), "stored": stored,
        "lost": len(acked) - distinct, "doubled": sum(1 for _, n in per_image if n > 1),
        "database": "sqlite (WAL)",
    }
