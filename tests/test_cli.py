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


def run(settings: Settings, *args: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir)}
    env.pop("FLATCELL_DATABASE_URL", None)
    proc = subprocess.run([sys.executable, "-m", "flatcell.cli", *args], env=env,
                          capture_output=True, text=True, timeout=120)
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


@pytest.mark.parametrize("cmd", [["db", "upgrade"], ["bootstrap", "--synthetic", "3"]])
def test_setup_commands_are_repeatable(settings: Settings, cmd: list[str]) -> None:
    run(settings, *cmd)
    run(settings, *cmd)


def test_jobs_commands(settings: Settings) -> None:
    bad = run(settings, "jobs", "submit", "flatten", "-p", "policy=nope", "-p", "trials=1", ok=False)
    assert bad.returncode == 2 and "unknown policy 'nope'" in bad.stderr
    job_id = run(settings, "jobs", "submit", "generate", "-p", "count=2", "--no-follow").stdout.strip()
    assert job_id == "1"
    assert "generate     queued" in run(settings, "jobs", "list").stdout
    run(settings, "jobs", "cancel", job_id)
    shown = json.loads(run(settings, "jobs", "show", job_id).stdout)
    assert shown["status"] == "cancelled" and shown["params"]["count"] == 2
    again = run(settings, "jobs", "cancel", job_id, ok=False)
    assert again.returncode == 2 and "already cancelled" in again.stderr
    missing = run(settings, "jobs", "show", "99", ok=False)
    assert missing.returncode == 2 and "job 99 does not exist" in missing.stderr
