"""`flatcell rl round`, run as a user runs it: collect, train, register; a rerun resumes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import Job, PolicyVersion, WorkerRow
from flatcell.db.session import Database
from tests.helpers import child_env, share_sim_library

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]
# Three trials: the round's held-out trial (split_by_trial) must leave it an exploitation one.
ROUND = ["rl", "round", "--parent", "learned/il@1", "--explore-trials", "1",
         "--exploit-trials", "2", "--max-ops", "1", "--pretrain-epochs", "1",
         "--joint-epochs", "1", "--name", "r", "--branches", "1", "--pn-imitation", "1",
         "--json"]


def flatcell(settings: Settings, *args: str) -> subprocess.CompletedProcess[str]:
    share_sim_library(settings.data_dir)
    env = child_env(settings.data_dir, MUJOCO_GL="egl")
    return subprocess.run([sys.executable, "-m", "cli", *args], env=env, capture_output=True,
                          text=True, timeout=1500)


@pytest.mark.shipped  # as `flatcell bootstrap` leaves it (tests/test_cli.py runs that)
def test_a_round_in_one_command_then_resumed(settings: Settings, db: Database) -> None:
    bad = flatcell(settings, *ROUND, "--with-jobs", "one")
    assert bad.returncode == 2 and "comma-separated job ids" in bad.stderr
    first = flatcell(settings, *ROUND)
    assert first.returncode == 0, first.stderr
    out = json.loads(first.stdout)
    dataset = out["dataset"]
    assert out["policy"] == "learned/r@1" and dataset["exploited"] == 2
    # Every collected state was also tried with one branch, exploration and exploitation alike:
    # a branch is an exploration tuple of its step's state.
    assert dataset["branched"] == 3 and dataset["explored"] == 1 + 3
    assert dataset["tuples"] == 6 and 0.0 <= out["anchored_states"] <= 1.0
    with db.session() as s:
        kinds = {j.kind: j.status.value for j in s.scalars(select(Job))}
        row = s.scalar(select(PolicyVersion).where(PolicyVersion.name == "r"))
    assert kinds == {"collect": "succeeded", "rl": "succeeded"}
    with db.session() as s:  # the round's in-process worker signed off
        assert list(s.scalars(select(WorkerRow))) == []
    assert row is not None and row.config["parent"] == "learned/il@1"
    assert row.config["rl"]["anchor"] == "best" and row.config["rl"]["pn_imitation"] == 1.0
    # The same command again finds its jobs by their keys: nothing new is collected or trained.
    again = flatcell(settings, *ROUND)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["rl_job"] == out["rl_job"]
    with db.session() as s:
        assert s.scalar(select(func.count(Job.id))) == 3
        assert s.scalar(select(func.count(PolicyVersion.id))
                        .where(PolicyVersion.name == "r")) == 1
