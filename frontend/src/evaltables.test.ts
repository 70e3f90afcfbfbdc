import { describe, expect, it } from "vitest";
import { byFabric, distinct, latestRows, pool, sortFabrics, table2 } from "./evaltables";
import type { EvaluationPublic } from "./types";

function row(over: Partial<EvaluationPublic>): EvaluationPublic {
  return {
    job_id: 1, policy: "random", policy_version: "1", fabric: "I", tier: "buckles", seed_list: "table2",
    trials: 10, final_success_rate: 0.5, one_op_success_rate: 0.1, mean_operations: 5, std_operations: 1,
    min_operations: 3, max_operations: 7, max_ops: 10, created_at: "2025-01-01T00:00:00+00:00", ...over,
  };
}

const ALL = { policy: "all", fabric: "all", tier: "all" };

/** population mean and std of a list, to check the pooling against raw samples */
function stats(xs: number[]): [number, number] {
  const m = xs.reduce((s, x) => s + x, 0) / xs.length;
  return [m, Math.sqrt(xs.reduce((s, x) => s + (x - m) ** 2, 0) / xs.length)];
}

describe("latestRows", () => {
  it("keeps the newest row of each policy, fabric and tier", () => {
    const old = row({ job_id: 1, final_success_rate: 0.2 });
    const recent = row({ job_id: 2, final_success_rate: 0.9, created_at: "2025-02-01T00:00:00+00:00" });
    const other = row({ job_id: 1, tier: "corner" });
    const out = latestRows([recent, old, other]);
    expect(out).toHaveLength(2);
    expect(out.find((r) => r.tier === "buckles")?.final_success_rate).toBe(0.9);
  });

  it("breaks a tie in time by the later job", () => {
    expect(latestRows([row({ job_id: 7, trials: 3 }), row({ job_id: 4 })])[0].trials).toBe(3);
  });
});

describe("pool", () => {
  it("weights rates and means by trials and pools the standard deviation", () => {
    const a = [1, 2, 3, 2]; // fabric I
    const b = [5, 7, 6, 6, 8, 4]; // fabric II
    const [ma, sa] = stats(a);
    const [mb, sb] = stats(b);
    const p = pool("x", [
      row({ fabric: "I", trials: 4, mean_operations: ma, std_operations: sa, final_success_rate: 1, one_op_success_rate: 0.25, min_operations: 1, max_operations: 3 }),
      row({ fabric: "II", trials: 6, mean_operations: mb, std_operations: sb, final_success_rate: 0.5, one_op_success_rate: 0, min_operations: 4, max_operations: 8 }),
    ]);
    const [m, s] = stats([...a, ...b]);
    expect(p.trials).toBe(10);
    expect(p.final_success_rate).toBeCloseTo(0.7);
    expect(p.one_op_success_rate).toBeCloseTo(0.1);
    expect(p.mean_operations).toBeCloseTo(m);
    expect(p.std_operations).toBeCloseTo(s);
    expect([p.min_operations, p.max_operations]).toEqual([1, 8]);
  });
});

describe("table2", () => {
  const rows = [
    row({ policy: "wrinkle", fabric: "I", trials: 10, final_success_rate: 0.8 }),
    row({ policy: "wrinkle", fabric: "II", trials: 30, final_success_rate: 0.4 }),
    row({ policy: "random", fabric: "I", trials: 10, final_success_rate: 0.1 }),
    row({ policy: "random", fabric: "I", tier: "corner", trials: 10, final_success_rate: 0.3 }),
  ];

  it("has one row per policy over the filtered fabrics", () => {
    const t = table2(rows, ALL);
    expect(t.map((r) => r.policy)).toEqual(["random", "wrinkle"]);
    expect(t[1].trials).toBe(40);
    expect(t[1].final_success_rate).toBeCloseTo(0.5);
    expect(t[0].final_success_rate).toBeCloseTo(0.2);
  });

  it("applies the filters before pooling", () => {
    const t = table2(rows, { ...ALL, fabric: "II" });
    expect(t.map((r) => [r.policy, r.trials])).toEqual([["wrinkle", 30]]);
    expect(table2(rows, { ...ALL, tier: "corner" }).map((r) => r.final_success_rate)).toEqual([0.3]);
    expect(table2(rows, { ...ALL, policy: "nobody" })).toEqual([]);
  });
});

describe("byFabric", () => {
  it("makes a policy × fabric grid with gaps where a policy was not run", () => {
    const g = byFabric(
      [
        row({ policy: "oracle", fabric: "IV", final_success_rate: 1 }),
        row({ policy: "oracle", fabric: "II", final_success_rate: 0.9 }),
        row({ policy: "random", fabric: "II", final_success_rate: 0.2 }),
      ],
      ALL,
    );
    expect(g.fabrics).toEqual(["II", "IV"]);
    expect(g.rows.map((r) => r.policy)).toEqual(["oracle", "random"]);
    expect(g.rows[0].cells.IV?.final_success_rate).toBe(1);
    expect(g.rows[1].cells.IV).toBeUndefined();
  });
});

describe("fabric order", () => {
  it("orders roman numerals by value, others after", () => {
    expect(sortFabrics(["IV", "II", "X", "I", "III", "cotton", "IX"])).toEqual(["I", "II", "III", "IV", "IX", "X", "cotton"]);
    expect(distinct([row({ fabric: "III" }), row({ fabric: "I" }), row({ fabric: "III" })], "fabric")).toEqual(["I", "III"]);
  });
});
