"""The `flatcell` command line, run as a user runs it: a real subprocess on a real database."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from flatcell.config import Settings
from flatcell.synth import synth_fabric
from tests.helpers import child_env, share_sim_library

pytestmark = pytest.mark.heavy


def run(settings: Settings, *args: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    share_sim_library(settings.data_dir)
    env = child_env(settings.data_dir)
    proc = subprocess.run([sys.executable, "-m", "cli", *args], env=env,
                          capture_output=True, text=True, timeout=600)
    if ok:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_keys_import_label_export(settings: Settings, tmp_path: Path) -> None:
    folder = tmp_path / "shots"
    (folder / "day1").mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(folder / "day1" / f"{i}.png"),
                    cv2.cvtColor(synth_fabric(40 + i).image, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "black.bmp"), np.zeros((64, 64, 3), np.uint8))
    (folder / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really")
    out = run(settings, "import-images", str(folder), "--fabric", "III")
    assert "3 added, 0 already present, 2 rejected" in out.stderr
    assert "no fabric found" in out.stderr and "broken.jpg" in out.stderr
    assert "0 added, 3 already present" in run(settings, "import-images", str(folder)).stderr

    key = run(settings, "keys", "create", "kim", "demonstrator").stdout.strip()
    assert key.startswith("fc_")
    bad = run(settings, "keys", "create", "kim", "admin", ok=False)
    assert bad.returncode == 2 and "already exists" in bad.stderr
    assert "kim" in run(settings, "keys", "list").stdout

    from flatcell.annotation import service
    from flatcell.auth import resolve_key
    from flatcell.db.session import Database

    db = Database(settings)
    with db.session(write=True) as s:
        kim = resolve_key(s, key)
        assert kim is not None
        image = service.next_image(s, kim, labels_per_image=1, lease_seconds=60)
        assert image is not None and image.fabric_type.code == "III"
        left = next(c for c in image.candidates if c.side.value == "left")
        right = next(c for c in image.candidates if c.side.value == "right")
        service.submit_label(s, kim, lease_token=image.lease_token, left_candidate_id=left.id,
                             right_candidate_id=right.id)
    db.dispose()

    dest = tmp_path / "dataset"
    assert "1 labels exported" in run(settings, "export-dataset", str(dest)).stderr
    coco = json.loads((dest / "coco_keypoints.json").read_text())
    assert coco["annotations"][0]["keypoints"][:2] == [left.x, left.y]
    assert len(list(dest.glob("*.npz"))) == 1


def test_unknown_bench_and_format(settings: Settings, tmp_path: Path) -> None:
    proc = run(settings, "bench", "nope", ok=False)
    assert proc.returncode == 2 and "unknown benchmark 'nope'" in proc.stderr
    proc = run(settings, "export-dataset", str(tmp_path), "--format", "csv", ok=False)
    assert proc.returncode == 2 and "unknown format" in proc.stderr


def sqlite_dump(settings: Settings) -> list[str]:
    """Every statement that would rebuild the database: its schema and every row."""
    import sqlite3

    con = sqlite3.connect(settings.data_dir / "flatcell.db")
    try:
        return list(con.iterdump())
    finally:
        con.close()


def data_files(settings: Settings) -> dict[str, str]:
    """Every file under the data directory but the database, by path, with its SHA-256."""
    import hashlib

    return {str(p.relative_to(settings.data_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(settings.data_dir.rglob("*"))
            if p.is_file() and not p.name.startswith("flatcell.db")}


def test_db_upgrade_creates_the_database_and_a_second_run_changes_nothing(tmp_path: Path) -> None:
    from alembic.script import ScriptDirectory

    from flatcell.db.migrate import alembic_config

    fresh = Settings(data_dir=tmp_path / "fresh", _env_file=None)  # type: ignore[call-arg]
    fresh.data_dir.mkdir()
    # Before it, a command says what to run, in one line, not with a traceback.
    for command in (("keys", "list"), ("bootstrap",), ("synth-images", "1")):
        early = run(fresh, *command, ok=False)
        assert early.returncode == 2 and "Traceback" not in early.stderr, (command, early.stderr)
        assert "no such table" in early.stderr and "run `flatcell db upgrade`" in early.stderr
    assert "database at head" in run(fresh, "db", "upgrade").stderr
    first = sqlite_dump(fresh)
    head = ScriptDirectory.from_config(alembic_config(fresh.database_url)).get_current_head()
    assert f"INSERT INTO \"alembic_version\" VALUES('{head}');" in first
    # (a table that a migration altered in batch mode is re-created with its name quoted)
    assert any(line.startswith(("CREATE TABLE jobs (", 'CREATE TABLE "jobs" (')) for line in first)
    run(fresh, "db", "upgrade")
    assert sqlite_dump(fresh) == first


def test_bootstrap_a_second_time_changes_nothing(settings: Settings) -> None:
    from sqlalchemy import func, select

    from flatcell.auth import resolve_key
    from flatcell.db.models import Annotator, Image, Job, PolicyVersion
    from flatcell.db.session import Database
    from flatcell.images import encode_png
    from flatcell.policies.shipped import SHIPPED
    from flatcell.synth import synth_fabric

    first_run = run(settings, "bootstrap", "--synthetic", "3")
    for item in SHIPPED:
        assert f"registered the shipped policy {item.policy_name}" in first_run.stderr
    keyfile = settings.data_dir / "starter-keys.txt"
    starter = keyfile.read_text()
    db_after, files_after = sqlite_dump(settings), data_files(settings)

    assert keyfile.stat().st_mode & 0o777 == 0o600
    starter_keys = [line.split()[1] for line in starter.splitlines()]
    assert all(k in first_run.stderr for k in starter_keys)  # shown once, when created

    second_run = run(settings, "bootstrap", "--synthetic", "3")
    assert "registered the shipped policy" not in second_run.stderr
    # Never again: compose runs bootstrap at every start, and its output lands in logs.
    assert not any(k in second_run.stderr for k in starter_keys)
    assert str(keyfile) in second_run.stderr
    assert keyfile.read_text() == starter  # the same keys, not new ones
    assert sqlite_dump(settings) == db_after  # not a row added, changed or removed
    assert data_files(settings) == files_after

    # What the one bootstrap made: four working keys (a client's for REST scripts), the seeded
    # images, no job, the policies.
    import hashlib

    db = Database(settings)
    with db.session() as s:
        roles = sorted(s.scalars(select(Annotator.role)))
        keys = [line.split()[1] for line in starter.splitlines()]
        assert sorted(resolve_key(s, k).role.value for k in keys) == \
            sorted(r.value for r in roles) == ["admin", "client", "demonstrator", "supervisor"]
        shas = sorted(s.scalars(select(Image.sha256).where(Image.source == "synthetic")))
        assert s.scalar(select(func.count(Job.id))) == 0  # --synthetic: nothing to render
        shipped = {(v.name, v.version) for v in s.scalars(select(PolicyVersion))}
    db.dispose()
    seeded = sorted(hashlib.sha256(encode_png(synth_fabric(i, size=settings.image_size,
                                                           full_area_px=settings.full_area_px)
                                              .image)).hexdigest() for i in range(3))
    assert shas == seeded  # synthetic seeds 0, 1, 2: the same images on every machine
    assert shipped == {(item.name, item.version) for item in SHIPPED if item.path.exists()}


def test_no_command_prints_the_database_password(settings: Settings) -> None:
    """`flatcell worker` and `db upgrade` say which database they use, without its password."""
    url = "postgresql+psycopg://flatcell:s3cret-pw@127.0.0.1:1/flatcell"
    env = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir),
           "FLATCELL_DATABASE_URL": url, "FLATCELL_VIEWER_ENABLED": "false"}
    for args in (["worker", "--once"], ["db", "upgrade"]):
        proc = subprocess.run([sys.executable, "-m", "cli", *args], env=env,
                              capture_output=True, text=True, timeout=600)
        assert "s3cret-pw" not in proc.stdout + proc.stderr, args
    from flatcell.secrets import safe_url

    assert safe_url(url) == "postgresql+psycopg://flatcell:***@127.0.0.1:1/flatcell"


def test_jobs_commands(settings: Settings) -> None:
    bad = run(settings, "jobs", "submit", "flatten", "-p", "policy=nope", "-p", "trials=1",
              ok=False)
    assert bad.returncode == 2 and "unknown policy 'nope'" in bad.stderr
    job_id = run(settings, "jobs", "submit", "generate", "-p", "count=2",
                 "--no-follow").stdout.strip()
    assert job_id == "1"
    assert "generate     queued" in run(settings, "jobs", "list").stdout
    run(settings, "jobs", "cancel", job_id)
    shown = json.loads(run(settings, "jobs", "show", job_id).stdout)
    assert shown["status"] == "cancelled" and shown["params"]["count"] == 2
    # The service's refusal of a second cancel, in the command's words: exit 2, its message.
    again = run(settings, "jobs", "cancel", job_id, ok=False)
    assert again.returncode == 2 and "already cancelled" in again.stderr


def test_jobs_submit_follows_to_the_result(settings: Settings, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.worker.helpers import start_worker, stop

    monkeypatch.setenv("FLATCELL_VIEWER_ENABLED", "false")
    worker = start_worker(settings, lease_s=5, log=tmp_path / "worker.log")
    try:
        out = run(settings, "jobs", "submit", "flatten", "-p", "policy=random", "-p", "trials=1",
                  "-p", "max_ops=1", "-p", "seed_start=5")
    finally:
        stop(worker)
    job_id, result = out.stdout.strip().splitlines()
    assert json.loads(result)["trials"] == 1  # the result, not only the bar
    assert f"job {job_id} succeeded: 1 trials, " in out.stderr
    assert "ETA" in out.stderr


def test_train_refuses_a_projection_loss_it_would_never_use(settings: Settings) -> None:
    bad = run(settings, "jobs", "submit", "train", "-p", "an_epochs=10", "--no-follow", ok=False)
    assert bad.returncode == 2
    assert "proj_from_epoch 31 is past an_epochs 10" in bad.stderr


def stored_seed_lists(settings: Settings) -> dict[str, list[int]]:
    from sqlalchemy import select

    from flatcell.db.models import SeedList
    from flatcell.db.session import Database

    db = Database(settings)
    with db.session() as s:
        out = {r.name: list(r.seeds) for r in s.scalars(select(SeedList))}
    db.dispose()
    return out


def add_seed_list(settings: Settings, name: str, seeds: list[int]) -> None:
    from flatcell.db.session import Database
    from flatcell.seedlists import create_seed_list

    db = Database(settings)
    with db.session(write=True) as s:
        create_seed_list(s, name, seeds)
    db.dispose()


def test_seeds_commands(settings: Settings, tmp_path: Path) -> None:
    good = tmp_path / "good.txt"
    good.write_text("11\n\n  12 \n13\n")
    assert run(settings, "seeds", "add", "mine", "--file", str(good)).stdout == \
        "seed list mine: 3 seeds\n"
    assert run(settings, "seeds", "show", "mine").stdout.split() == ["11", "12", "13"]
    assert run(settings, "seeds", "list").stdout.split() == ["mine", "3", "table2", "50"]

    bad = tmp_path / "bad.txt"
    bad.write_text("1\n2\nabc\n")
    # (the file's other faults, an empty one among them, are tests/flatcell/test_seedlists.py's)
    # (a name taken is the service's refusal: tests/flatcell/test_seedlists.py, the API's)
    for name, path, message in [("b", bad, "bad.txt: line 3: 'abc' is not an integer"),
                                ("m", tmp_path / "missing.txt", "cannot read")]:
        proc = run(settings, "seeds", "add", name, "--file", str(path), ok=False)
        assert proc.returncode == 2 and "error:" in proc.stderr and message in proc.stderr
        assert proc.stdout == ""
    assert stored_seed_lists(settings) == {"table2": list(range(5000, 5050)),
                                           "mine": [11, 12, 13]}
    missing = run(settings, "seeds", "show", "nope", ok=False)
    assert missing.returncode == 2 and "no seed list named 'nope'" in missing.stderr
    assert missing.stdout == ""


def test_evaluate_here(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> None:
    from sqlalchemy import select

    from flatcell.db.models import EvaluationRow, Job, WorkerRow
    from flatcell.db.session import Database

    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    add_seed_list(settings, "two", [5000, 5001])  # `seeds add`: test_seeds_commands
    # A refused job (an unknown policy is refused the same way: test_jobs_commands).
    proc = run(settings, "evaluate", "--policies", "random", "--seed-list", "nope", ok=False)
    assert proc.returncode == 2 and "unknown seed list 'nope'" in proc.stderr
    assert proc.stdout == ""

    proc = run(settings, "evaluate", "--policies", "random", "--seed-list", "two",
               "--max-ops", "1", "--json")
    out = json.loads(proc.stdout)  # one JSON object and nothing else
    assert proc.stdout.count("\n") == 1
    assert "viser" not in proc.stderr.lower()  # no 3-D viewer was started
    assert {k: out[k] for k in ("seed_list", "tier", "max_ops")} == \
        {"seed_list": "two", "tier": "buckles", "max_ops": 1}
    [row] = out["rows"]
    assert row["policy"] == "random" and row["fabric"] == "I" and row["trials"] == 2
    assert row["policy_version"]
    assert 0.0 <= row["one_op_success_rate"] <= row["final_success_rate"] <= 1.0
    assert row["min_operations"] == row["max_operations"] == 1 and row["std_operations"] == 0.0

    db = Database(settings)
    with db.session() as s:
        jobs = list(s.scalars(select(Job)))
        stored = s.scalar(select(EvaluationRow).where(EvaluationRow.job_id == out["job_id"]))
        workers = list(s.scalars(select(WorkerRow)))
    db.dispose()
    assert [(j.id, j.kind, j.status.value) for j in jobs] == [(out["job_id"], "evaluate",
                                                               "succeeded")]
    assert stored is not None and stored.trials == 2 and stored.seed_list == "two"
    assert stored.final_success_rate == row["final_success_rate"]
    assert workers == []  # the in-process worker left no row behind


def worker_rows(settings: Settings) -> list[tuple[str, int | None]]:
    from sqlalchemy import select

    from flatcell.db.models import WorkerRow
    from flatcell.db.session import Database

    db = Database(settings)
    with db.session() as s:
        rows = [(w.id, w.job_id) for w in s.scalars(select(WorkerRow))]
    db.dispose()
    return rows


def label_synthetic(settings: Settings, count: int) -> None:
    """``count`` synthetic images, each labelled by a demonstrator: a train job's data without
    a simulator (the oracle's labels are tests/worker/test_learning_jobs.py's)."""
    from flatcell.annotation import service
    from flatcell.auth import create_key
    from flatcell.db.session import Database
    from flatcell.images import encode_png
    from flatcell.ingest import ingest
    from flatcell.storage import Store

    db = Database(settings)
    try:
        with db.session(write=True) as s:
            for i in range(count):
                png = encode_png(synth_fabric(40 + i, size=settings.image_size,
                                              full_area_px=settings.full_area_px).image)
                ingest(s, Store(settings.data_dir), png, settings, source="synthetic")
            dee = create_key(s, "dee", "demonstrator")[0]
            for _ in range(count):
                image = service.next_image(s, dee, labels_per_image=1, lease_seconds=60)
                assert image is not None and image.lease_token is not None
                left = next(c for c in image.candidates if c.side.value == "left")
                right = next(c for c in image.candidates if c.side.value == "right")
                service.submit_label(s, dee, lease_token=image.lease_token,
                                     left_candidate_id=left.id, right_candidate_id=right.id)
    finally:
        db.dispose()


def test_train_here_leaves_no_worker_row(settings: Settings) -> None:
    """`flatcell train` runs its job on an in-process worker, which signs off however the job
    ends: failed (nothing labelled to learn from yet), then succeeded (its result on stdout)."""
    tiny = ["train", "--name", "tiny", "--image-size", "32", "--pn-width", "4", "--pn-epochs",
            "1", "--an-epochs", "2", "--proj-from-epoch", "2", "--sources", "human"]
    proc = run(settings, *tiny, ok=False)
    assert proc.returncode == 1 and proc.stdout == ""
    assert "job 1 failed: only 0 labelled images" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert worker_rows(settings) == []

    label_synthetic(settings, 2)  # two images: the fewest a train job takes
    proc = run(settings, *tiny)
    assert json.loads(proc.stdout)["policy"] == "learned/tiny@1"  # its result, nothing else
    assert "job 2 succeeded: registered learned/tiny@1" in proc.stderr
    assert worker_rows(settings) == []


def test_ctrl_c_cancels_a_job_run_here(settings: Settings, tmp_path: Path) -> None:
    """Ctrl-C during `flatcell evaluate` (the helper train and rl round share) cancels the job
    it runs, waits for the run to end and removes the in-process worker's row; exit 130."""
    import signal

    from sqlalchemy import select

    from flatcell.db.models import Job, Trial
    from flatcell.db.session import Database
    from tests.worker.helpers import wait_for

    add_seed_list(settings, "many", [5000 + i for i in range(500)])  # far more than it will run
    env = child_env(settings.data_dir, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    log = tmp_path / "evaluate.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "cli", "evaluate", "--policies", "random",
                                 "--seed-list", "many", "--json"], env=env,
                                stdout=subprocess.PIPE, stderr=out,
                                # Ctrl-C's own default, even under a runner started with `&`
                                # (whose children ignore SIGINT)
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    db = Database(settings)
    try:
        def trial_running() -> bool:
            assert proc.poll() is None, log.read_text()
            with db.session() as s:
                return s.scalar(select(Trial.id).where(Trial.job_id == 1)) is not None

        wait_for(trial_running, 120, "the evaluation's first trial")
        assert [job_id for _, job_id in worker_rows(settings)] == [1]  # the worker runs job 1
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = log.read_text()
    assert proc.returncode == 130, stderr
    assert "job 1: cancelled" in stderr and "Traceback" not in stderr
    assert stdout == b""
    with db.session() as s:
        job = s.get(Job, 1)
        assert job is not None and job.kind == "evaluate" and job.status.value == "cancelled"
    db.dispose()
    assert worker_rows(settings) == []


def _table_shot(seed: int, cloth: str | None = None) -> np.ndarray:
    """A grey table with sensor noise; ``cloth``: a flat 120 × 140 px cloth on it, "plain"
    (dark) or "checks" (dark squares and light ones in the table's own colour)."""
    rng = np.random.default_rng(seed)
    img = np.full((256, 256, 3), (180, 180, 185), np.float32)
    if cloth is not None:
        img[70:190, 60:200] = (40, 25, 60)
        if cloth == "checks":
            ys, xs = np.mgrid[70:190, 60:200]
            light = ((ys - 70) // 40 + (xs - 60) // 40) % 2 == 1  # 40-px squares
            img[70:190, 60:200][light] = (180, 180, 185)
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_perception_captures_the_table_and_measures_the_flat_area_or_says_why_not(
        settings: Settings, tmp_path: Path) -> None:
    shots = []
    for name, seed, cloth in [("empty0", 0, None), ("empty1", 1, None), ("empty2", 2, None),
                              ("plain", 9, "plain"), ("checks", 9, "checks")]:
        shots.append(tmp_path / f"{name}.png")
        cv2.imwrite(str(shots[-1]), cv2.cvtColor(_table_shot(seed, cloth), cv2.COLOR_RGB2BGR))
    made = run(settings, "perception", "background", *[f"--image={p}" for p in shots[:3]])
    assert "the empty table from 3 frame(s)" in made.stdout
    flat = run(settings, "perception", "flat-area", f"--image={shots[3]}")
    stored = json.loads((settings.data_dir / "perception" / "flat-area.json").read_text())
    assert stored["area_px"] == pytest.approx(120 * 140, rel=0.02), flat.stdout
    assert stored["method"] == "background"
    # a print in the table's colour: its dark squares touch only at their corners; joined into
    # one cloth, but the light squares on its edge are the table's: the area would be short
    refused = run(settings, "perception", "flat-area", f"--image={shots[4]}", ok=False)
    assert refused.returncode == 2
    assert "print is the table's own colour" in refused.stderr
    assert "another colour" in refused.stderr
    assert json.loads((settings.data_dir / "perception" / "flat-area.json").read_text()) == stored
