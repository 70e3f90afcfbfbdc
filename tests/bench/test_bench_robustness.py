"""`flatcell bench robustness --json --quick` on a bootstrapped data dir: an evaluate job per
appearance set and pipeline, run in the bench's process; one row each, with how many trials the
confidence check refused."""

from __future__ import annotations

import pytest

from flatcell.appearances import CLEAN, HELD_OUT
from flatcell.config import Settings
from tests.bench.helpers import bench_json

pytestmark = pytest.mark.heavy


@pytest.mark.shipped  # the shipped policies registered, as `flatcell bootstrap` leaves them
def test_robustness_bench_rows_per_set_and_the_old_pipeline_refused_on_the_floor(
        settings: Settings) -> None:
    # --quick: the first policy and the first two sets (clean, then the first held-out one).
    # The policy trained on varied pictures, with the old pipeline beside it: it acts in one
    # operation on both sets, so the smoke run is short.
    figures = bench_json("robustness", settings.data_dir,
                         FLATCELL_BENCH_POLICIES="learned/rl@3",
                         FLATCELL_BENCH_OLD="learned/rl@3")
    assert figures["seeds"] == 1
    held_out = HELD_OUT[0]
    rows = {(r["appearance"], r["perception"]): r for r in figures["rows"]}
    # The old pipeline only on a held-out set: on the clean picture it is the same pipeline.
    assert set(rows) == {(CLEAN, "auto"), (held_out, "auto"), (held_out, "white-on-black")}
    assert len({r["job_id"] for r in rows.values()}) == 3  # a job each
    for row in rows.values():
        assert row["policy"] == "learned/rl@3" and row["trials"] == 1
        assert 0 <= row["one_op_success_rate"] <= row["final_success_rate"] <= 1
    # With the background model neither picture is refused.
    assert rows[(CLEAN, "auto")]["refused"] == rows[(held_out, "auto")]["refused"] == 0
    # White on black on a light wood floor: the mask is the floor, so the trial is refused
    # before any operation, not pulled on the floor (docs/perception.md).
    assert held_out == "wood-floor"
    old = rows[(held_out, "white-on-black")]
    assert old["refused"] == 1 and old["mean_operations"] == 0 and old["final_success_rate"] == 0
