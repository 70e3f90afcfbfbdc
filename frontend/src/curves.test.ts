import { describe, expect, it } from "vitest";
import { curveSeries, learnedPolicies, metricLabel, metricsPath, networkLabel, summaryRows } from "./curves";

describe("curveSeries", () => {
  it("groups by network in the order pn, an, critic and by metric, sorted by epoch", () => {
    const s = curveSeries([
      { network: "critic", name: "td", epoch: 1, value: 3 },
      { network: "an", name: "val_mse", epoch: 2, value: 0.5 },
      { network: "an", name: "val_mse", epoch: 1, value: 0.9 },
      { network: "pn", name: "val_loss", epoch: 1, value: 1.2 },
      { network: "an", name: "train_mse", epoch: 1, value: 1.0 },
      { network: "pn", name: "val_loss", epoch: 2, value: NaN },
    ]);
    expect(s.map((x) => x.network)).toEqual(["pn", "an", "critic"]);
    expect(s[1].metrics.map((m) => m.name)).toEqual(["train_mse", "val_mse"]);
    expect(s[1].metrics[1].points).toEqual([{ x: 1, y: 0.9 }, { x: 2, y: 0.5 }]);
    expect(s[0].metrics[0].points).toEqual([{ x: 1, y: 1.2 }]); // NaN dropped
  });
});

describe("policies", () => {
  it("lists only learned ones and puts the name in the path as is", () => {
    const ps = learnedPolicies([
      { name: "random", version: "1", kind: "builtin" },
      { name: "learned/pa@1", version: "1", kind: "learned" },
    ]);
    expect(ps.map((p) => p.name)).toEqual(["learned/pa@1"]);
    expect(metricsPath("learned/pa@1")).toBe("/api/policies/learned/pa@1/metrics");
    expect(metricsPath("learned/a b@2")).toBe("/api/policies/learned/a%20b@2/metrics");
  });
});

describe("labels for people", () => {
  it("names networks and metrics in words, and a key nobody named without underscores", () => {
    expect(networkLabel("pn")).toBe("Proposal network (PN)");
    expect(networkLabel("critic_val")).toBe("Critic, validation");
    expect(metricLabel("val_mse")).toBe("validation error (MSE)");
    expect(metricLabel("val_top_k")).toBe("val top k");
  });

  it("leaves a shipped policy's build names out of its summary and flattens nested counts", () => {
    const rows = summaryRows({
      parent: "learned/rl@1", trained_as: "learned/r2p@1", trained_parent: "learned/r1p@1",
      samples: { train: 956, val: 106 }, val_mse: 0.018750097, pn_from: null, dataset: { jobs: [3] },
    });
    expect(rows.map((r) => [r.label, r.value])).toEqual([
      ["trained from", "learned/rl@1"], ["labelled samples", "train 956 · validation 106"],
      ["validation error (MSE)", "0.01875"],
    ]);
    expect(JSON.stringify(rows)).not.toContain("r1p");
  });
});
