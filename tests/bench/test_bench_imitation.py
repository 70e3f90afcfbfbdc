"""`flatcell bench imitation --json --quick`: the imitation gap per decision, each shipped
policy's pair executed in the simulated cell beside the oracle's label."""

from __future__ import annotations

import pytest
import torch

from flatcell.policies.shipped import SHIPPED
from tests.bench.helpers import bench_json

pytestmark = pytest.mark.heavy


def test_imitation_bench_breaks_the_gap_down_per_decision() -> None:
    figures = bench_json("imitation")
    assert figures["trials"] == 1 and 0 <= figures["label_executed"]["one_op_success"] <= 1
    # --quick: the first and the last shipped policy, each decision run once, on the first of
    # the two that has it.
    first, last = SHIPPED[0], SHIPPED[-1]
    assert set(figures["checkpoints"]) == {first.policy_name, last.policy_name}
    ran = [(name, v) for name, variants in figures["checkpoints"].items() for v in variants]
    decisions = [v for _, v in ran]
    assert sorted(decisions) == sorted(set(decisions))  # none twice
    assert {"an_raw", "an_snapped", "pn_alone"} <= set(decisions)
    for name, variant in ran:
        row = figures["checkpoints"][name][variant]
        assert 0 <= row["one_op_success"] <= 1 and row["point_error_px_median"] >= 0
    # The critic's decision runs on a checkpoint with a critic (an RL round), never on one
    # without: the first (imitation) has none, the last (RL) has one.
    for item in (first, last):
        has_critic = "critic" in torch.load(item.path, map_location="cpu", weights_only=True)
        assert ("critic_k8" in figures["checkpoints"][item.policy_name]) == has_critic, (
            item.policy_name)
