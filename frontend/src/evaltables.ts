// The paper's Table 2 and Figure 14 as HTML, from what the server has already pooled
// (GET /api/evaluations/table2, /by-fabric): nothing is computed here, only shown.
import { esc, num, pct, signed } from "./html";
import type { ByFabric, EvaluationFigures, Table2Row } from "./types";

export interface Filters {
  policy: string; // "all" or a value
  fabric: string;
  tier: string;
  shape: string;
}

export const ALL = "all";
export const FIELDS = ["policy", "fabric", "tier", "shape"] as const;

/** The query string of the filters: "all" is no filter. */
export function query(f: Filters): string {
  const q = new URLSearchParams();
  for (const k of FIELDS) if (f[k] !== ALL) q.set(k, f[k]);
  const s = q.toString();
  return s ? `?${s}` : "";
}

/** A filter's options, "all" first; the value kept if it is still offered, else "all". */
export function options(values: string[], keep: string): { html: string; value: string } {
  return {
    html: [ALL, ...values].map((v) => `<option value="${esc(v)}">${esc(v)}</option>`).join(""),
    value: values.includes(keep) ? keep : ALL,
  };
}

/** Operations as the paper writes them: mean ± std (min–max). */
export function operations(r: EvaluationFigures): string {
  return `${num(r.mean_operations, 2)} ± ${num(r.std_operations, 2)} (${esc(r.min_operations)}–${esc(r.max_operations)})`;
}

/** The worst trial's coverage change (final − initial) as a cell: signed, 2 decimals, "–" when
 * not recorded, a warning when a trial left the cloth worse than it found it. */
export function worstChangeCell(v: number | null | undefined): string {
  const worse = typeof v === "number" && v < 0;
  return `<td class="worst${worse ? " warning" : ""}">${signed(v)}</td>`;
}

export function table2Body(rows: Table2Row[]): string {
  if (!rows.length) return `<tr class="empty"><td colspan="6">No rows</td></tr>`;
  return rows
    .map(
      (r) => `<tr data-policy="${esc(r.policy)}">
        <td class="policy">${esc(r.policy)}</td><td class="trials">${esc(r.trials)}</td>
        <td class="final">${pct(r.final_success_rate)}</td><td class="one-op">${pct(r.one_op_success_rate)}</td>
        <td class="ops">${operations(r)}</td>${worstChangeCell(r.worst_coverage_change)}</tr>`,
    )
    .join("");
}

export function byFabricHead(g: ByFabric): string {
  return `<tr><th>Policy</th>${g.fabrics.map((fab) => `<th data-fabric="${esc(fab)}">${esc(fab)}</th>`).join("")}</tr>`;
}

export function byFabricBody(g: ByFabric): string {
  if (!g.data.length) return `<tr class="empty"><td>No rows</td></tr>`;
  return g.data
    .map(
      (r) => `<tr data-policy="${esc(r.policy)}"><td class="policy">${esc(r.policy)}</td>${g.fabrics
        .map((fab) => {
          const c: EvaluationFigures | undefined = r.cells[fab];
          const bar = c ? `<span class="bar" style="width:${(c.final_success_rate * 100).toFixed(1)}%"></span>` : "";
          return `<td data-fabric="${esc(fab)}" title="${c ? `${c.trials} trials` : "not evaluated"}">${bar}<span class="val">${c ? pct(c.final_success_rate) : "–"}</span></td>`;
        })
        .join("")}</tr>`,
    )
    .join("");
}
