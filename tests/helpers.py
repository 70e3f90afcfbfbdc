"""Test helpers shared across packages: a real uvicorn server on loopback, image bytes."""

from __future__ import annotations

import os
import socket
import ssl
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import httpx
import numpy as np
import uvicorn

from flatcell.config import Settings
from flatcell.images import encode_png
from flatcell.storage import Store
from flatcell.synth import synth_fabric
from sim import library

PATIENCE_S = 300.0  # how long a test waits for a condition: far above a slow machine's need


# The test run's one simulator state library (tests/conftest.py makes it, or names the folder
# this variable already names): every test process shares it.
SIM_LIBRARY_ENV = "FLATCELL_TEST_SIM_LIBRARY"


def shared_sim_library() -> Path:
    """The run's simulator state library: a start that one test settled, the next loads
    (bit-identical, as tests/sim/test_sim_cell.py holds) instead of settling it again, about
    1.4 CPU-s a start. Many tests start from the same few seeds."""
    return Path(os.environ[SIM_LIBRARY_ENV])


def child_env(data_dir: Path, **more: str) -> dict[str, str]:
    """The environment of a flatcell process a test starts on ``data_dir``: this process's,
    the data dir set, no database URL (the child opens the data dir's own SQLite database),
    then ``more``."""
    env = {k: v for k, v in os.environ.items() if k != "FLATCELL_DATABASE_URL"}
    return {**env, "FLATCELL_DATA_DIR": str(data_dir), **more}


def share_sim_library(data_dir: Path) -> None:
    """The data dir's simulator library (``Store.sim_library``, what its workers and cells
    use) is the run's shared one, unless the data dir has one of its own already."""
    library.link(Store(data_dir).sim_library, shared_sim_library())


@contextmanager
def running_server(settings: Settings) -> Iterator[str]:
    """The real app served by uvicorn in a thread on 127.0.0.1; yields its base URL."""
    from backend.main import create_app

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(settings), log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + PATIENCE_S
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.01)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()


def fabric_png(seed: int, size: int = 256, full_area_px: int = 16384) -> bytes:
    return encode_png(synth_fabric(seed, size=size, full_area_px=full_area_px).image)


def encode(rgb: np.ndarray, ext: str) -> bytes:
    ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


# One TLS context for every test client: httpx builds a new one (loading the CA bundle, ~40 ms
# of CPU) for each client otherwise, and the tests make thousands of clients for plain HTTP.
_TLS = ssl.create_default_context()


def client(base: str, key: str | None = None) -> httpx.Client:
    # TCP_NODELAY: httpx's sync client writes headers and body separately, and Nagle's
    # algorithm with the server's delayed ACK would add ~40 ms to every request.
    nodelay = httpx.HTTPTransport(verify=_TLS, socket_options=[
        (socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)])
    return httpx.Client(base_url=base, headers={"X-API-Key": key} if key else {},
                        timeout=PATIENCE_S, transport=nodelay)



def hold_sqlite_write_lock(path: Path, seconds: float) -> threading.Thread:
    """Another process's long write, as a thread: BEGIN IMMEDIATE on the SQLite file at
    ``path``, then nothing for ``seconds``. Returns once the lock is held; join the thread to
    wait for its release."""
    import sqlite3

    held = threading.Event()

    def hold() -> None:
        con = sqlite3.connect(path, isolation_level=None)
        con.execute("BEGIN IMMEDIATE")
        held.set()
        time.sleep(seconds)
        con.execute("ROLLBACK")
        con.close()

    thread = threading.Thread(target=hold, daemon=True)
    thread.start()
    assert held.wait(PATIENCE_S), "could not take the write lock"
    return thread
