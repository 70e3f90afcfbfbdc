"""The same migrations and the same queue code on a real PostgreSQL server."""

from __future__ import annotations

import threading

from sqlalchemy import create_engine, func, inspect, select, text

from flatcell.config import Settings
from flatcell.db.migrate import downgrade, upgrade
from flatcell.db.models import JobRun, JobStatus
from flatcell.db.session import Database
from flatcell.jobs import service


def test_migrations_and_concurrent_claims_on_postgres(postgres_url: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    upgrade(postgres_url)
    downgrade(postgres_url, "base")
    upgrade(postgres_url)
    engine = create_engine(postgres_url)
    assert {"jobs", "steps", "annotations"} <= set(inspect(engine).get_table_names())
    with engine.connect() as c:
        assert c.execute(text("select count(*) from fabric_types")).scalar() == 4
    engine.dispose()

    settings = Settings(data_dir=tmp_path, database_url=postgres_url, _env_file=None)  # type: ignore[call-arg]
    db = Database(settings)
    with db.session(write=True) as s:
        for i in range(120):
            service.create_job(s, "generate", {"count": 1, "seed_start": i}, created_by=None)
    claimed: dict[str, list[int]] = {}

    def claimer(name: str) -> None:
        mine = claimed.setdefault(name, [])
        while True:
            with db.session(write=True) as s:
                job = service.claim(s, name, lease_s=60)
                if job is None:
                    return
                mine.append(job.id)
            with db.session(write=True) as s:
                service.finish(s, mine[-1], name, JobStatus.succeeded)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    ids = [j for js in claimed.values() for j in js]
    assert sorted(ids) == list(range(1, 121))  # every job once: SKIP LOCKED, no double claim
    assert sum(1 for js in claimed.values() if js) >= 2
    with db.session() as s:
        assert s.scalar(select(func.count(JobRun.id))) == 120
        assert service.count_jobs(s, JobStatus.succeeded) == 120
    db.dispose()
