"""Start the real API as its own process on a free loopback port, for benchmarks."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def api_process(data_dir: Path, database_url: str | None = None, **env: str) -> Iterator[str]:
    """`flatcell serve` in a subprocess with FLATCELL_DATA_DIR=data_dir (and its SQLite
    database, unless database_url names another); yields its base URL."""
    with api_server(data_dir, database_url, env=env) as (base, _):
        yield base


@contextmanager
def api_server(data_dir: Path, database_url: str | None = None, *, start_timeout_s: float = 30,
               env: dict[str, str] | None = None) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """As `api_process`, yielding the process too (for those who measure it)."""
    port = free_port()
    full_env = {**os.environ, "FLATCELL_DATA_DIR": str(data_dir), "FLATCELL_API_HOST": "127.0.0.1",
                "FLATCELL_API_PORT": str(port), **(env or {})}
    full_env.pop("FLATCELL_DATABASE_URL", None)
    if database_url is not None:
        full_env["FLATCELL_DATABASE_URL"] = database_url
    log = open(data_dir / "api.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve"], env=full_env,
                            stdout=subprocess.DEVNULL, stderr=log)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, proc, data_dir / "api.log", start_timeout_s)
        yield base, proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def wait_healthy(base: str, proc: subprocess.Popen[bytes], log: Path, timeout_s: float) -> None:
    """Until the API at ``base`` answers its health check; its log's end if it dies first."""
    deadline = time.monotonic() + timeout_s
    # One client for every poll: a new one per poll builds a TLS context (~40 ms of CPU) ten
    # times a second while the API starts.
    with httpx.Client(timeout=2) as client:
        while True:
            try:
                if client.get(f"{base}/api/health").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the API did not start: {last_lines(log)}")
            time.sleep(0.1)


def last_lines(path: Path, n: int = 40) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
