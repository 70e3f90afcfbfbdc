"""Fixtures: a fresh migrated SQLite database per test (with the shipped policies registered for
a test marked `shipped`), the real server, keys for each role."""
# ruff: noqa: E402 - the thread settings below come before any import that loads torch or numpy

from __future__ import annotations

import os

# One compute thread per process, in every test process and the processes they start (before
# torch or numpy is imported): make test runs 4 test processes on 2 cores, and torch's OpenMP
# and OpenBLAS threads spin while they wait for a core another process holds. The critic's
# tests took 47 CPU-s with their default 2 threads beside other work, 5 CPU-s with 1.
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import json
import resource
import shutil
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

import sim  # noqa: F401 - MUJOCO_GL's headless default, before a test module imports mujoco
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.session import Database
from flatcell.storage import Store
from tests.helpers import SIM_LIBRARY_ENV, client, running_server

# pytest-timeout's limits (the ini's `timeout` and each `timeout` mark) are written for this
# machine alone; a machine several times slower, or this one under other work, must not fail on
# them: each is stretched by this factor. They only stop a test that hangs.
TIMEOUT_FACTOR = 3


# Test files marked `heavy` (a worker, a training run or a bench: tens of CPU-seconds) or `e2e`
# (a browser) run first: pytest-xdist hands out whole files in collection order, and a heavy
# file left for last keeps one process busy while the others idle.
FIRST_MARKS = ("heavy", "e2e")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    first = {item.path for item in items
             if any(item.get_closest_marker(m) for m in FIRST_MARKS)}
    items.sort(key=lambda item: item.path not in first)  # stable: files stay whole, in order
    for item in items:
        mark = item.get_closest_marker("timeout")
        base = float(mark.args[0]) if mark and mark.args else float(
            item.config.getini("timeout") or 0)
        if base > 0:
            item.add_marker(pytest.mark.timeout(base * TIMEOUT_FACTOR), append=False)


# One simulator state library for the run (tests.helpers.shared_sim_library): made by the first
# process (the xdist controller, whose workers inherit the variable) and removed by it at the
# end; a folder the variable already names is used and kept (a cache across runs).
_MADE_LIBRARY = pytest.StashKey[Path]()


def pytest_configure(config: pytest.Config) -> None:
    if not os.environ.get(SIM_LIBRARY_ENV):
        path = Path(tempfile.mkdtemp(prefix="flatcell-test-sim-library-"))
        os.environ[SIM_LIBRARY_ENV] = str(path)
        config.stash[_MADE_LIBRARY] = path


def pytest_unconfigure(config: pytest.Config) -> None:
    made = config.stash.get(_MADE_LIBRARY, None)
    if made is not None:
        shutil.rmtree(made, ignore_errors=True)
        os.environ.pop(SIM_LIBRARY_ENV, None)


# FLATCELL_TEST_CPU=FILE: each test's CPU-seconds, its process's and its finished children's
# (workers, CLI runs, benches), appended to FILE as one JSON line a test (docs/testing.md).
CPU_REPORT = os.environ.get("FLATCELL_TEST_CPU")


def _cpu_s() -> tuple[float, float]:
    own, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                       resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Iterator[None]:
    if not CPU_REPORT:
        yield
        return
    (own, children), start, began = _cpu_s(), time.monotonic(), time.time()
    yield
    own_after, children_after = _cpu_s()
    with open(CPU_REPORT, "a") as out:
        out.write(json.dumps({"id": item.nodeid, "self": round(own_after - own, 2),
                              "children": round(children_after - children, 2),
                              "wall": round(time.monotonic() - start, 2),
                              "began": round(began, 2),
                              "worker": os.environ.get("PYTEST_XDIST_WORKER", "")}) + "\n")


@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One database migrated to head; each test gets a copy (much faster than migrating)."""
    path = tmp_path_factory.mktemp("template") / "flatcell.db"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def shipped_template(tmp_path_factory: pytest.TempPathFactory, migrated_template: Path) -> Path:
    """A data directory as `flatcell bootstrap` leaves it for the shipped policies: migrated,
    each shipped policy registered (rows, curves, its checkpoint copied in). Registering takes
    seconds, so it is done once; a test marked `shipped` starts from a copy."""
    from flatcell.policies.shipped import SHIPPED, register_shipped

    data = tmp_path_factory.mktemp("shipped") / "data"
    data.mkdir()
    shutil.copy(migrated_template, data / "flatcell.db")
    database = Database(Settings(data_dir=data, _env_file=None))  # type: ignore[call-arg]
    try:
        with database.session(write=True) as s:
            assert register_shipped(s, data) == [x.policy_name for x in SHIPPED]
    finally:
        database.dispose()
    return data


@pytest.fixture
def settings(request: pytest.FixtureRequest, tmp_path: Path, migrated_template: Path) -> Settings:
    data = tmp_path / "data"
    if request.node.get_closest_marker("shipped"):
        shutil.copytree(request.getfixturevalue("shipped_template"), data)
    else:
        data.mkdir()
        shutil.copy(migrated_template, data / "flatcell.db")
    return Settings(data_dir=data, _env_file=None)  # type: ignore[call-arg]


@pytest.fixture
def db(settings: Settings) -> Iterator[Database]:
    database = Database(settings)
    yield database
    database.dispose()


@pytest.fixture
def store(settings: Settings) -> Store:
    return Store(settings.data_dir)


@dataclass
class Keys:
    admin: str
    supervisor: str
    client: str
    demonstrator: str
    demonstrator2: str


@pytest.fixture
def keys(db: Database) -> Keys:
    with db.session(write=True) as s:
        return Keys(
            admin=create_key(s, "ada", "admin")[1],
            supervisor=create_key(s, "sam", "supervisor")[1],
            client=create_key(s, "lab-scheduler", "client")[1],
            demonstrator=create_key(s, "dee", "demonstrator")[1],
            demonstrator2=create_key(s, "don", "demonstrator")[1],
        )


@pytest.fixture
def server(settings: Settings, keys: Keys) -> Iterator[str]:
    with running_server(settings) as base:
        yield base


@pytest.fixture
def as_role(server: str, keys: Keys) -> Iterator[dict[str, httpx.Client]]:
    clients = {role: client(server, getattr(keys, role)) for role in
               ("admin", "supervisor", "client", "demonstrator", "demonstrator2")}
    clients["anonymous"] = client(server)
    yield clients
    for c in clients.values():
        c.close()


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A real PostgreSQL server for this test session (on 127.0.0.1, a free port)."""
    import tempfile

    from tests.postgres import postgres_server

    # Not under pytest's tmp: its folders are private to root, and the server runs as postgres.
    root = Path(tempfile.mkdtemp(prefix="flatcell-pg-"))
    root.chmod(0o755)
    try:
        with postgres_server(root) as url:
            yield url
    finally:
        shutil.rmtree(root, ignore_errors=True)
