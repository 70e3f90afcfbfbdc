"""`flatcell bench perception --json --quick`: segmentation against the empty table's model
on every appearance set, and the confidence check's refusals of bad frames."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatcell.appearances import APPEARANCE_SETS
from tests.bench.helpers import bench_json

pytestmark = pytest.mark.heavy


def test_perception_bench_scores_every_set_and_refuses_the_bad_frames(
        tmp_path: Path) -> None:
    figures = bench_json("perception", tmp_path)  # the run's library: the start may be settled
    assert figures["seeds"] == 1  # --quick: the first table2 start, as each set draws it
    for name in APPEARANCE_SETS:
        row = figures[name]
        assert row["good_frames"] == 1 and row["bad_frames"] == 3  # three bad frames per start
        assert row["bad_refused"] == 3 and row["good_refused"] == 0, (name, row)
        assert 0 < row["render_ms_median"] < 5000 and 0 < row["perceive_ms_median"] < 5000
        # the coverage the cell judges by is the true one within a few points, on every set
        assert 0.95 < row["coverage_over_true_mean"] < 1.05, (name, row)
        if name != "clean":  # a textured picture: segmented against its table's model
            assert row["iou_background_mean"] > 0.9, (name, row)
    assert figures["clean"]["iou_white_on_black_mean"] > 0.95
    assert figures["wood-floor"]["iou_white_on_black_mean"] < 0.5  # the old pipeline's failure
