"""A throwaway PostgreSQL server on 127.0.0.1 for the tests that need the real thing."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tests.helpers import PATIENCE_S


def _bin(name: str) -> str:
    for version in sorted(Path("/usr/lib/postgresql").glob("*"), reverse=True):
        path = version / "bin" / name
        if path.exists():
            return str(path)
    found = shutil.which(name)
    if found is None:
        raise RuntimeError("PostgreSQL is not installed: `make postgres` installs Debian's package")
    return found


def _as_postgres(args: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root; drop to the postgres user when we are root."""
    return ["runuser", "-u", "postgres", "--", *args] if os.geteuid() == 0 else args


@contextmanager
def postgres_server(root: Path) -> Iterator[str]:
    """initdb, start on a free port, create a database; yields a SQLAlchemy URL."""
    root.mkdir(parents=True, exist_ok=True)
    data, sock = root / "pgdata", root / "sock"
    sock.mkdir(exist_ok=True)
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subprocess.run(_as_postgres([_bin("initdb"), "-D", str(data), "-U", "postgres",
                                 "--auth=trust", "-E", "UTF8"]),
                   check=True, capture_output=True)
    # -t: pg_ctl's own wait is 60 s by default, short of what a slow machine may need.
    subprocess.run(_as_postgres([_bin("pg_ctl"), "-D", str(data), "-l", str(root / "log"), "-w",
                                 "-t", str(int(PATIENCE_S)),
                                 "-o", f"-p {port} -k {sock} -c listen_addresses=127.0.0.1 "
                                       f"-c fsync=off -c max_connections=100",
                                 "start"]), check=True, capture_output=True)
    try:
        deadline = time.monotonic() + PATIENCE_S
        while subprocess.run(_as_postgres([_bin("pg_isready"), "-h", "127.0.0.1", "-p",
                                           str(port)]), capture_output=True).returncode != 0:
            if time.monotonic() > deadline:
                raise RuntimeError("PostgreSQL did not start")
            time.sleep(0.1)
        subprocess.run(_as_postgres([_bin("createdb"), "-h", "127.0.0.1", "-p", str(port),
                                     "-U", "postgres", "flatcell"]), check=True,
                       capture_output=True)
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/flatcell"
    finally:
        subprocess.run(_as_postgres([_bin("pg_ctl"), "-D", str(data), "-m", "immediate",
                                     "stop"]), capture_output=True)
