"""The 3-D viewer's cost and what its browsers receive.

Operations run on one simulated cell, interleaved: each seed once with the viewer detached (the
cell's frame hook unset: what a worker with FLATCELL_VIEWER_ENABLED=false does per operation)
and once attached as a worker attaches it (frame hook plus the decision overlays), with 0, 1 and
5 websocket clients connected. The clients run in a separate process, as browsers would, and
count the messages, bytes and cloth updates they receive while an attached operation runs.

8 seeds; ``--quick`` (a smoke run): 1, its start settled once and then loaded from a state
library in a temporary folder (bit-identical: sim/cell.py), not settled again for every run."""

from __future__ import annotations

import multiprocessing as mp
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

CLOTH_NODE = b"/cell/cloth"  # every cloth update on the wire names its node
CLIENT_COUNTS = (0, 1, 5)


def _client_process(url: str, n: int, ready: Any, stop: Any, out: Any) -> None:
    """n websocket clients; sends back one list of (monotonic time, bytes, cloth updates) each."""
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    from sim.viewer import VISER_PROTOCOL

    logs: list[list[tuple[float, int, int]]] = [[] for _ in range(n)]
    connected = threading.Barrier(n + 1)

    def client(log: list[tuple[float, int, int]]) -> None:
        with connect(url, subprotocols=[Subprotocol(VISER_PROTOCOL)], max_size=None,
                     compression=None, open_timeout=10) as ws:
            connected.wait()
            while not stop.is_set():
                try:
                    data = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                raw = data if isinstance(data, bytes) else data.encode()
                log.append((time.monotonic(), len(raw), raw.count(CLOTH_NODE)))

    threads = [threading.Thread(target=client, args=(log,), daemon=True) for log in logs]
    for t in threads:
        t.start()
    connected.wait(timeout=30)
    ready.set()
    for t in threads:
        t.join()
    out.put(logs)


def _received(logs: list[list[tuple[float, int, int]]],
              windows: list[tuple[float, float]]) -> dict[str, float]:
    """Per client, per second of attached operation: cloth updates and kB."""
    seconds = sum(b - a for a, b in windows)
    frames, kbytes = [], []
    for log in logs:
        inside = [(n, c) for t, n, c in log if any(a <= t <= b + 0.05 for a, b in windows)]
        frames.append(sum(c for _, c in inside) / seconds)
        kbytes.append(sum(n for n, _ in inside) / 1000 / seconds)
    return {"cloth_frames_per_s": round(float(np.mean(frames)), 1),
            "cloth_frames_per_s_min": round(float(np.min(frames)), 1),
            "kb_per_s": round(float(np.mean(kbytes)), 1)}


def run(quick: bool = False) -> dict[str, Any]:
    from flatcell.cell import Action
    from flatcell.perception import perceive
    from sim.cell import SimCell
    from sim.viewer import CellViewer

    seeds = list(range(1 if quick else 8))
    library = tempfile.TemporaryDirectory(prefix="flatcell-viewer-") if quick else None
    viewer = CellViewer(port=8080)  # the next free port when 8080 is taken
    url = f"ws://127.0.0.1:{viewer.port}"
    cell = SimCell("I", library=Path(library.name) if library else None)
    ctx = mp.get_context("spawn")
    out: dict[str, Any] = {"bench": "viewer", "fps_target": round(1.0 / viewer.period, 1),
                           "seeds": len(seeds), "clients": {}}

    def operate(seed: int, attached: bool) -> tuple[float, float, float]:
        obs = cell.reset(seed)
        seen = perceive(obs.image, full_area_px=cell.full_area_px)
        c = seen.candidates
        rng = np.random.default_rng(seed)
        action = Action.from_array(np.concatenate([c.left[rng.integers(len(c.left))],
                                                   c.right[rng.integers(len(c.right))]]))
        t0 = time.monotonic()
        if attached:  # what a worker does per operation (worker/episodes.py)
            viewer.show_observation(obs.image)
            viewer.show_decision(obs.calibration, action=action,
                                 candidates_px=(c.left, c.right))
        cell.on_frame = viewer.on_frame if attached else None
        cell.execute(action)
        cell.on_frame = None
        t1 = time.monotonic()
        return t0, t1, t1 - t0

    try:
        operate(seeds[0], True)  # warm-up: first IK, first meshes
        for n in CLIENT_COUNTS:
            ready, stop, q = ctx.Event(), ctx.Event(), ctx.Queue()
            proc = ctx.Process(target=_client_process, args=(url, n, ready, stop, q),
                               daemon=True) if n else None
            if proc is not None:
                proc.start()
                if not ready.wait(60):
                    raise RuntimeError(f"{n} viewer clients did not connect")
                time.sleep(1.0)  # the scene's backlog goes out on connect
            off, on, windows = [], [], []
            for seed in seeds:
                off.append(operate(seed, False)[2])
                a, b, dt = operate(seed, True)
                on.append(dt)
                windows.append((a, b))
            row: dict[str, Any] = {
                "operation_s_off": round(float(np.median(off)), 3),
                "operation_s_on": round(float(np.median(on)), 3),
                # Paired by seed (the same operation twice), so the cloth's variety cancels.
                "overhead_pct": round(100 * float(np.median(np.array(on) / np.array(off) - 1)), 1),
            }
            if proc is not None:
                stop.set()
                logs = q.get(timeout=30)
                proc.join(timeout=10)
                row.update(_received(logs, windows))
            out["clients"][str(n)] = row
        out["frames_drawn"] = viewer.frames_drawn
        out["overhead_pct_max"] = max(r["overhead_pct"] for r in out["clients"].values())
        out["overhead_target_pct"] = 10.0
    finally:
        cell.close()
        viewer.close()
        if library is not None:
            library.cleanup()
    return out
