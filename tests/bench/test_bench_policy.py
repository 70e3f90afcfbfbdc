"""`flatcell bench policy --json --quick`: the shipped decision's cost beside the paper's
networks, on the real networks and a simulated camera image."""

from __future__ import annotations

import pytest
import torch

from flatcell.policies.shipped import SHIPPED
from tests.bench.helpers import bench_json

pytestmark = pytest.mark.heavy


def test_policy_bench_times_the_shipped_decision_beside_the_paper_network() -> None:
    figures = bench_json("policy")
    shipped = figures["shipped"]
    assert figures["shipped_decision_median_ms"] == shipped["whole"]["median_ms"] > 0
    # The first shipped policy, as its file describes it (whatever the release ships).
    first = SHIPPED[0]
    config = torch.load(first.path, map_location="cpu", weights_only=True)["config"]
    assert shipped["policy"] == first.policy_name
    assert shipped["crop_side"] == config["crop_side"]
    assert shipped["perception"]["median_ms"] < shipped["whole"]["p90_ms"]
    assert figures["paper_256"]["attention"]["median_ms"] > 0
    assert figures["networks_by_size"]["64"]["pn_samples_per_s"] > 0
