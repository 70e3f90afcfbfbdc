"""`flatcell bench disk --quick`: the figures add up."""

from __future__ import annotations

from bench.disk import run


def test_disk_bench_quick() -> None:
    f = run(quick=True)
    assert (f["gc_trials"], f["gc_step_states"], f["gc_replay_files"]) == (90, 450, 450)
    assert (f["left_replay_files"], f["left_step_states"]) == (50, 50)  # the running job's
    assert f["backup_integrity"] == "ok"
    assert f["rows_in_backup"] >= f["commits_before_backup"]
    assert f["db_mb_after_vacuum"] < f["db_mb_before_vacuum"]
    assert f["walk_files"] == 20_000
