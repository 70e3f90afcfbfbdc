"""`flatcell bench imitation --json --quick`: the imitation gap per decision, each shipped
policy's pair executed in the simulated cell beside the oracle's label."""

from __future__ import annotations

import torch

from flatcell.policies.shipped import SHIPPED
from tests.bench.helpers import bench_json


def test_imitation_bench_breaks_the_gap_down_per_decision() -> None:
    figures = bench_json("imitation")
    assert figures["trials"] == 1 and 0 <= figures["label_executed"]["one_op_success"] <= 1
    # --quick: the first and the last shipped policy.
    assert set(figures["checkpoints"]) == {SHIPPED[0].policy_name, SHIPPED[-1].policy_name}
    for item in (SHIPPED[0], SHIPPED[-1]):
        variants = figures["checkpoints"][item.policy_name]
        assert {"an_raw", "an_snapped", "pn_alone"} <= set(variants)
        for row in variants.values():
            assert 0 <= row["one_op_success"] <= 1 and row["point_error_px_median"] >= 0
        # A checkpoint with a critic (an RL round) has its decision too; one without has none.
        has_critic = "critic" in torch.load(item.path, map_location="cpu", weights_only=True)
        assert ("critic_k8" in variants) == has_critic, item.policy_name
