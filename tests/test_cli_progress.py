"""The progress line a job run here shows: an rl job's epoch reads like a train job's (an rl
job's latest figures name a phase, not a network; reading a network killed `run_job_here`)."""

from __future__ import annotations

from cli.progress import latest
from flatcell.db.models import Job, JobStatus


def test_the_latest_epoch_of_a_train_and_an_rl_job() -> None:
    train = Job(kind="train", status=JobStatus.running, params={}, result={"latest": {
        "network": "pn", "epoch": 3, "epochs": 40, "train_loss": 0.25, "val_loss": 0.5}})
    assert latest(train) == " · pn epoch 3/40 train_loss 0.25 val_loss 0.5"
    rl = Job(kind="rl", status=JobStatus.running, params={}, result={"latest": {
        "phase": "joint", "epoch": 7, "epochs": 13, "val_mse": 0.105046}})
    assert latest(rl) == " · joint epoch 7/13 val_mse 0.105"
    done = Job(kind="rl", status=JobStatus.succeeded, params={}, result={"policy": "x"})
    assert latest(done) == ""
