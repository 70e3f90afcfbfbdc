"""`flatcell bench disk --quick`: the figures add up (against each other and the sizes the bench
reports, so resizing the bench needs no test edit)."""

from __future__ import annotations

from bench.disk import run


def test_disk_bench_quick() -> None:
    f = run(quick=True)
    trials, per_trial = f["trials"], f["steps_per_trial"]
    assert trials > 0 and per_trial > 0
    # gc frees whole finished trials, a snapshot and a replay for each of their steps, and
    # keeps the running job's trials.
    assert 0 < f["gc_trials"] < trials
    assert f["gc_step_states"] == f["gc_replay_files"] == f["gc_trials"] * per_trial
    left = (trials - f["gc_trials"]) * per_trial
    assert f["left_replay_files"] == f["left_step_states"] == left
    assert f["gc_freed_mb"] > 0
    assert f["backup_integrity"] == "ok"
    assert f["rows_in_backup"] >= f["commits_before_backup"] > 0  # a consistent snapshot
    assert f["db_mb_after_vacuum"] < f["db_mb_before_vacuum"]
    assert f["walk_files"] > 0 and f["walk_files_per_s"] > 0
