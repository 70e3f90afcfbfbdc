// The paper's Table 2 and Figure 14 from stored evaluation rows, kept pure.
import type { EvaluationPublic } from "./types";

export interface Filters {
  policy: string; // "all" or a value
  fabric: string;
  tier: string;
}

export const ALL = "all";

/** A policy over every row that passed the filters, pooled by trials. */
export interface PolicyRow {
  policy: string;
  trials: number;
  final_success_rate: number;
  one_op_success_rate: number;
  mean_operations: number;
  std_operations: number; // of the pooled trials (population, as the server's np.std)
  min_operations: number;
  max_operations: number;
}

function newer(a: EvaluationPublic, b: EvaluationPublic): boolean {
  const ta = Date.parse(a.created_at);
  const tb = Date.parse(b.created_at);
  if (ta !== tb) return ta > tb;
  return a.job_id > b.job_id;
}

/** The newest row of each (policy, fabric, tier): a later evaluation replaces an earlier one. */
export function latestRows(rows: EvaluationPublic[]): EvaluationPublic[] {
  const out = new Map<string, EvaluationPublic>();
  for (const r of rows) {
    const k = JSON.stringify([r.policy, r.fabric, r.tier]);
    const old = out.get(k);
    if (!old || newer(r, old)) out.set(k, r);
  }
  return [...out.values()];
}

export function applyFilters(rows: EvaluationPublic[], f: Filters): EvaluationPublic[] {
  return rows.filter(
    (r) =>
      (f.policy === ALL || r.policy === f.policy) &&
      (f.fabric === ALL || r.fabric === f.fabric) &&
      (f.tier === ALL || r.tier === f.tier),
  );
}

/** Pool rows (one policy, several fabrics or tiers) into one, weighting by trials. */
export function pool(policy: string, rows: EvaluationPublic[]): PolicyRow {
  const n = rows.reduce((s, r) => s + r.trials, 0);
  const w = (f: (r: EvaluationPublic) => number) => (n ? rows.reduce((s, r) => s + f(r) * r.trials, 0) / n : 0);
  const mean = w((r) => r.mean_operations);
  // E[x²] of each group is std² + mean²; the pooled variance is E[x²] − mean².
  const meanSq = w((r) => r.std_operations ** 2 + r.mean_operations ** 2);
  return {
    policy,
    trials: n,
    final_success_rate: w((r) => r.final_success_rate),
    one_op_success_rate: w((r) => r.one_op_success_rate),
    mean_operations: mean,
    std_operations: Math.sqrt(Math.max(0, meanSq - mean ** 2)),
    min_operations: rows.length ? Math.min(...rows.map((r) => r.min_operations)) : 0,
    max_operations: rows.length ? Math.max(...rows.map((r) => r.max_operations)) : 0,
  };
}

function byPolicy(rows: EvaluationPublic[]): Map<string, EvaluationPublic[]> {
  const out = new Map<string, EvaluationPublic[]>();
  for (const r of rows) out.set(r.policy, [...(out.get(r.policy) ?? []), r]);
  return out;
}

/** Table 2: one row per policy, sorted by name. */
export function table2(rows: EvaluationPublic[], f: Filters): PolicyRow[] {
  const groups = byPolicy(applyFilters(latestRows(rows), f));
  return [...groups.keys()].sort().map((p) => pool(p, groups.get(p)!));
}

const ROMAN: Record<string, number> = { I: 1, V: 5, X: 10, L: 50, C: 100 };

function romanValue(s: string): number | null {
  if (!/^[IVXLC]+$/.test(s)) return null;
  let total = 0;
  for (let i = 0; i < s.length; i++) {
    const v = ROMAN[s[i]];
    total += i + 1 < s.length && ROMAN[s[i + 1]] > v ? -v : v;
  }
  return total;
}

/** Fabric codes in order: I, II, III, IV, …, then anything else alphabetically. */
export function sortFabrics(fabrics: Iterable<string>): string[] {
  return [...new Set(fabrics)].sort((a, b) => {
    const ra = romanValue(a);
    const rb = romanValue(b);
    if (ra !== null && rb !== null) return ra - rb;
    if (ra !== null) return -1;
    if (rb !== null) return 1;
    return a.localeCompare(b);
  });
}

export interface ByFabric {
  fabrics: string[];
  rows: { policy: string; cells: Record<string, PolicyRow | undefined> }[];
}

/** Figure 14: final success per policy and fabric type (tiers pooled). */
export function byFabric(rows: EvaluationPublic[], f: Filters): ByFabric {
  const kept = applyFilters(latestRows(rows), f);
  const fabrics = sortFabrics(kept.map((r) => r.fabric));
  const groups = byPolicy(kept);
  return {
    fabrics,
    rows: [...groups.keys()].sort().map((policy) => {
      const mine = groups.get(policy)!;
      const cells: Record<string, PolicyRow | undefined> = {};
      for (const fab of fabrics) {
        const here = mine.filter((r) => r.fabric === fab);
        cells[fab] = here.length ? pool(policy, here) : undefined;
      }
      return { policy, cells };
    }),
  };
}

/** The distinct values of a field, for a filter's options. */
export function distinct(rows: EvaluationPublic[], field: "policy" | "fabric" | "tier"): string[] {
  const values = rows.map((r) => r[field]);
  return field === "fabric" ? sortFabrics(values) : [...new Set(values)].sort();
}
