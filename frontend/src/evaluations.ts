// The evaluations panel: filters, Table 2 (one row per policy) and Figure 14 (policy × fabric).
import { getJson } from "./api";
import { ALL, byFabric, distinct, type Filters, table2 } from "./evaltables";
import { errorMessage, esc, num, pct } from "./html";
import type { EvaluationPublic, ListOf } from "./types";

const FIELDS = ["policy", "fabric", "tier"] as const;

export class Evaluations {
  private rows: EvaluationPublic[] = [];
  private readonly status: HTMLElement;

  constructor(private readonly section: HTMLElement) {
    section.innerHTML = `
      <h2>Evaluations</h2>
      <div class="filters">
        ${FIELDS.map((f) => `<label>${f} <select id="filter-${f}"><option value="${ALL}">all</option></select></label>`).join("")}
      </div>
      <p id="evaluations-status" class="muted"></p>
      <h3>Table 2 <span class="muted">final success, one-operation success and operations per policy</span></h3>
      <div class="table-wrap"><table id="table2">
        <thead><tr><th>Policy</th><th>Trials</th><th>Final success</th><th>One-op success</th><th>Operations<br /><span class="muted">mean ± std (min–max)</span></th></tr></thead>
        <tbody></tbody>
      </table></div>
      <h3>Figure 14 <span class="muted">final success by fabric type</span></h3>
      <div class="table-wrap"><table id="by-fabric"><thead></thead><tbody></tbody></table></div>`;
    this.status = section.querySelector("#evaluations-status")!;
    for (const f of FIELDS) this.select(f).addEventListener("change", () => this.render());
  }

  private select(field: (typeof FIELDS)[number]): HTMLSelectElement {
    return this.section.querySelector<HTMLSelectElement>(`#filter-${field}`)!;
  }

  async load(): Promise<void> {
    try {
      const res = await getJson<ListOf<EvaluationPublic>>("/api/evaluations");
      this.rows = res.data;
      this.fillFilters();
      this.render();
    } catch (e) {
      this.status.textContent = errorMessage(e);
      this.status.classList.add("error");
    }
  }

  private fillFilters(): void {
    for (const f of FIELDS) {
      const sel = this.select(f);
      const keep = sel.value;
      const values = distinct(this.rows, f);
      sel.innerHTML = [ALL, ...values].map((v) => `<option value="${esc(v)}">${esc(v)}</option>`).join("");
      sel.value = values.includes(keep) ? keep : ALL;
    }
  }

  filters(): Filters {
    return { policy: this.select("policy").value, fabric: this.select("fabric").value, tier: this.select("tier").value };
  }

  render(): void {
    const f = this.filters();
    this.status.classList.remove("error");
    this.status.textContent = this.rows.length
      ? `${this.rows.length} stored rows; the latest per policy, fabric and tier are pooled by trials`
      : "No evaluations yet: run an evaluate job";
    const t2 = table2(this.rows, f);
    this.section.querySelector("#table2 tbody")!.innerHTML = t2.length
      ? t2
          .map(
            (r) => `<tr data-policy="${esc(r.policy)}">
              <td class="policy">${esc(r.policy)}</td><td class="trials">${esc(r.trials)}</td>
              <td class="final">${pct(r.final_success_rate)}</td><td class="one-op">${pct(r.one_op_success_rate)}</td>
              <td class="ops">${num(r.mean_operations, 2)} ± ${num(r.std_operations, 2)} (${esc(r.min_operations)}–${esc(r.max_operations)})</td></tr>`,
          )
          .join("")
      : `<tr class="empty"><td colspan="5">No rows</td></tr>`;
    const g = byFabric(this.rows, f);
    this.section.querySelector("#by-fabric thead")!.innerHTML =
      `<tr><th>Policy</th>${g.fabrics.map((fab) => `<th data-fabric="${esc(fab)}">${esc(fab)}</th>`).join("")}</tr>`;
    this.section.querySelector("#by-fabric tbody")!.innerHTML = g.rows.length
      ? g.rows
          .map(
            (r) => `<tr data-policy="${esc(r.policy)}"><td class="policy">${esc(r.policy)}</td>${g.fabrics
              .map((fab) => {
                const c = r.cells[fab];
                const bar = c ? `<span class="bar" style="width:${(c.final_success_rate * 100).toFixed(1)}%"></span>` : "";
                return `<td data-fabric="${esc(fab)}" title="${c ? `${c.trials} trials` : "not evaluated"}">${bar}<span class="val">${c ? pct(c.final_success_rate) : "–"}</span></td>`;
              })
              .join("")}</tr>`,
          )
          .join("")
      : `<tr class="empty"><td>No rows</td></tr>`;
  }
}
