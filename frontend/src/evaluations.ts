// The evaluations panel: filters, Table 2 (one row per policy) and Figure 14 (policy × fabric),
// as the server pools them; a filter change asks the server again.
import { getJson } from "./api";
import { ALL, byFabricBody, byFabricHead, FIELDS, type Filters, options, query, table2Body } from "./evaltables";
import { errorMessage } from "./html";
import type { ByFabric, EvaluationFilters, ListOf, Table2Row } from "./types";

export class Evaluations {
  private readonly status: HTMLElement;
  private gen = 0;

  constructor(private readonly section: HTMLElement) {
    section.innerHTML = `
      <h2>Evaluations</h2>
      <div class="filters">
        ${FIELDS.map((f) => `<label>${f} <select id="filter-${f}"><option value="${ALL}">all</option></select></label>`).join("")}
      </div>
      <p id="evaluations-status" class="muted"></p>
      <h3>Table 2 <span class="muted">final success, one-operation success and operations per policy</span></h3>
      <div class="table-wrap"><table id="table2">
        <thead><tr><th>Policy</th><th>Trials</th><th>Final success</th><th>One-op success</th><th>Operations<br /><span class="muted">mean ± std (min–max)</span></th><th title="the least final − initial coverage over the trials: below 0, a trial left the cloth worse than it found it">Worst Δcov</th></tr></thead>
        <tbody></tbody>
      </table></div>
      <h3>Figure 14 <span class="muted">final success by fabric type</span></h3>
      <div class="table-wrap"><table id="by-fabric"><thead></thead><tbody></tbody></table></div>`;
    this.status = section.querySelector("#evaluations-status")!;
    for (const f of FIELDS) this.select(f).addEventListener("change", () => void this.refresh());
  }

  private select(field: (typeof FIELDS)[number]): HTMLSelectElement {
    return this.section.querySelector<HTMLSelectElement>(`#filter-${field}`)!;
  }

  /** The filters' values, then the tables. */
  async load(): Promise<void> {
    const gen = ++this.gen;
    try {
      const values = await getJson<EvaluationFilters>("/api/evaluations/filters");
      if (gen !== this.gen) return;
      for (const f of FIELDS) {
        const sel = this.select(f);
        const o = options(values[f], sel.value);
        sel.innerHTML = o.html;
        sel.value = o.value;
      }
      this.status.dataset.stored = String(values.stored_rows);
      await this.refresh();
    } catch (e) {
      if (gen === this.gen) this.fail(e);
    }
  }

  filters(): Filters {
    return {
      policy: this.select("policy").value, fabric: this.select("fabric").value, tier: this.select("tier").value,
      shape: this.select("shape").value,
    };
  }

  /** The tables for the current filters; an answer overtaken by a later change is dropped. */
  async refresh(): Promise<void> {
    const gen = ++this.gen;
    const q = query(this.filters());
    try {
      const [t2, g] = await Promise.all([
        getJson<ListOf<Table2Row>>(`/api/evaluations/table2${q}`),
        getJson<ByFabric>(`/api/evaluations/by-fabric${q}`),
      ]);
      if (gen !== this.gen) return;
      const stored = Number(this.status.dataset.stored ?? 0);
      this.status.classList.remove("error");
      this.status.textContent = stored
        ? `${stored} stored rows; the latest per policy, fabric, tier and shape are pooled by trials`
        : "No evaluations yet: run an evaluate job";
      this.section.querySelector("#table2 tbody")!.innerHTML = table2Body(t2.data);
      this.section.querySelector("#by-fabric thead")!.innerHTML = byFabricHead(g);
      this.section.querySelector("#by-fabric tbody")!.innerHTML = byFabricBody(g);
    } catch (e) {
      if (gen === this.gen) this.fail(e);
    }
  }

  private fail(e: unknown): void {
    this.status.textContent = errorMessage(e);
    this.status.classList.add("error");
  }
}
