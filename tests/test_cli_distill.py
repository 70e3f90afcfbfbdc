"""`flatcell distill` end to end on one start: the teacher's decisions gathered on varied
pictures, a student trained and packed; the student loads as a policy that reads canonical
grey and acts on a varied picture. A run that gathers nothing says so."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED
from tests.helpers import shared_sim_library

pytestmark = pytest.mark.heavy

TEACHER = next(s for s in SHIPPED if (s.name, s.version) == ("rl", 2))


def distill(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "FLATCELL_DATA_DIR": str(tmp_path / "data"), "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-m", "cli", "distill", str(TEACHER.path),
                           "--work", str(tmp_path / "work"), *args], capture_output=True,
                          text=True, timeout=900, env=env)


def test_a_student_is_distilled_packed_and_acts_on_a_varied_picture(tmp_path: Path) -> None:
    out = tmp_path / "student.pt"
    # One start and the state after one operation: a state to train on and one held out.
    proc = distill(tmp_path, "--out", str(out), "--count", "1", "--pictures", "1", "--ops",
                   "1", "--epochs", "1", "--processes", "1", "--seed-start", "300000")
    assert proc.returncode == 0, proc.stderr[-3000:]
    student = LearnedPolicy(out)
    assert student.cfg.input_norm == "canonical" and student.critic is not None
    assert student.decision == LearnedPolicy(TEACHER.path).decision  # the teacher's options

    from flatcell.episode import Seeing
    from sim.cell import SimCell

    cell = SimCell("I", library=shared_sim_library())
    try:
        obs = cell.reset(5004, appearance="varied")
        seen = Seeing()(obs)
        action = student.act(seen, np.random.default_rng(0))
    finally:
        cell.close()
    mask = seen.segmentation.mask
    for x, y in (action.left, action.right):
        assert mask[int(y), int(x)]  # on the cloth

    # Trained again on the same data, with the print augmentation: its file records the data's
    # settings (not this command's defaults) and its parent, the teacher.
    again = tmp_path / "again.pt"
    proc = distill(tmp_path, "--out", str(again), "--reuse", "--epochs", "1", "--print-aug",
                   "1", "--clean-repeats", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = torch.load(again, map_location="cpu", weights_only=True)["summary"]
    assert summary["parent"] == TEACHER.policy_name
    settings = summary["distill"]["settings"]
    assert (settings["seed_start"], settings["count"], settings["pictures"], settings["ops"]) == \
        (300000, 1, 1, 1)
    assert settings["print_aug"] == 1 and settings["clean_repeats"] == 2
    assert summary["distill"]["gather"][0]["seeds"] == 1


def test_no_rows_is_a_clear_refusal(tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    np.savez(work / "part-0.npz", state=np.zeros(0))
    proc = distill(tmp_path, "--out", str(tmp_path / "s.pt"), "--reuse")
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "no distillation rows" in proc.stderr and not (tmp_path / "s.pt").exists()
