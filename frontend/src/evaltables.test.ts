// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import { byFabricBody, byFabricHead, operations, options, query, table2Body, worstChangeCell } from "./evaltables";
import { Evaluations } from "./evaluations";
import type { ByFabric, EvaluationFigures, Table2Row } from "./types";

function figures(over: Partial<EvaluationFigures> = {}): EvaluationFigures {
  return {
    trials: 11, final_success_rate: 6 / 11, one_op_success_rate: 1 / 11, mean_operations: 47 / 11,
    std_operations: Math.sqrt(618) / 11, min_operations: 1, max_operations: 8, rows: 3, worst_coverage_change: 0.1, ...over,
  };
}

const ALL = { policy: "all", fabric: "all", tier: "all", shape: "all" };

describe("query", () => {
  it("sends only the filters that are set", () => {
    expect(query(ALL)).toBe("");
    expect(query({ ...ALL, fabric: "II" })).toBe("?fabric=II");
    expect(query({ policy: "learned/a b", fabric: "I", tier: "corner", shape: "all" })).toBe("?policy=learned%2Fa+b&fabric=I&tier=corner");
    expect(query({ ...ALL, shape: "shirt-front" })).toBe("?shape=shirt-front");
    expect(query({ ...ALL, tier: "crumpled", shape: "circle" })).toBe("?tier=crumpled&shape=circle");
  });
});

describe("options", () => {
  it("offers all first and keeps a value still offered", () => {
    expect(options(["I", "II"], "II")).toEqual({ html: '<option value="all">all</option><option value="I">I</option><option value="II">II</option>', value: "II" });
    expect(options(["I"], "IV").value).toBe("all");
  });
});

describe("table2Body", () => {
  it("shows the server's figures as they are: rates as percentages, operations mean ± std (min–max)", () => {
    const rows: Table2Row[] = [{ policy: "random", ...figures() }, { policy: "<b>", ...figures({ trials: 5, final_success_rate: 0.8 }) }];
    const el = document.createElement("tbody");
    el.innerHTML = table2Body(rows);
    const tr = [...el.querySelectorAll("tr")];
    expect(tr.map((r) => r.dataset.policy)).toEqual(["random", "<b>"]);
    const cells = (r: Element) => [...r.querySelectorAll("td")].map((td) => td.textContent);
    expect(cells(tr[0])).toEqual(["random", "11", "54.5%", "9.1%", "4.27 ± 2.26 (1–8)", "+0.10"]);
    expect(cells(tr[1]).slice(0, 3)).toEqual(["<b>", "5", "80.0%"]);
    expect(operations(figures({ mean_operations: 2, std_operations: 0, min_operations: 2, max_operations: 2 }))).toBe("2.00 ± 0.00 (2–2)");
  });

  it("shows the worst trial's coverage change signed, a warning when a trial left the cloth worse", () => {
    const el = document.createElement("tbody");
    el.innerHTML = table2Body([
      { policy: "random", ...figures({ worst_coverage_change: -0.3149 }) },
      { policy: "wrinkle", ...figures({ worst_coverage_change: 0.1 }) },
      { policy: "old", ...figures({ worst_coverage_change: null }) },
      { policy: "older", ...figures({ worst_coverage_change: undefined }) },
    ]);
    const worst = [...el.querySelectorAll<HTMLElement>("td.worst")];
    expect(worst.map((td) => td.textContent)).toEqual(["−0.31", "+0.10", "–", "–"]);
    expect(worst.map((td) => td.classList.contains("warning"))).toEqual([true, false, false, false]);
    expect(worstChangeCell(0)).toBe('<td class="worst">+0.00</td>');
  });

  it("says so when there is nothing, across every column", () => {
    expect(table2Body([])).toContain("No rows");
    const table = document.createElement("table");
    const section = document.createElement("section");
    new Evaluations(section);
    table.innerHTML = `<tbody>${table2Body([])}</tbody>`;
    const columns = section.querySelectorAll("#table2 thead th").length;
    expect(columns).toBe(6);
    expect(table.querySelector("td")!.getAttribute("colspan")).toBe(String(columns));
    expect(section.querySelector("#table2 thead th:last-child")!.textContent).toBe("Worst Δcov");
  });
});

describe("byFabric", () => {
  const g: ByFabric = {
    fabrics: ["II", "IV"],
    data: [
      { policy: "oracle", cells: { II: figures({ final_success_rate: 0.9 }), IV: figures({ final_success_rate: 1, trials: 4 }) } },
      { policy: "random", cells: { II: figures({ final_success_rate: 0.2 }) } },
    ],
    count: 2,
  };

  it("draws the grid in the server's fabric order with gaps where a policy was not run", () => {
    const head = document.createElement("thead");
    head.innerHTML = byFabricHead(g);
    expect([...head.querySelectorAll("th[data-fabric]")].map((th) => th.textContent)).toEqual(["II", "IV"]);
    const body = document.createElement("tbody");
    body.innerHTML = byFabricBody(g);
    const cell = (policy: string, fab: string) => body.querySelector<HTMLElement>(`tr[data-policy="${policy}"] td[data-fabric="${fab}"]`)!;
    expect(cell("oracle", "IV").textContent).toBe("100.0%");
    expect(cell("oracle", "IV").title).toBe("4 trials");
    expect(cell("oracle", "II").querySelector<HTMLElement>(".bar")!.style.width).toBe("90%");
    expect(cell("random", "IV").textContent).toBe("–");
    expect(cell("random", "IV").title).toBe("not evaluated");
    expect(byFabricBody({ fabrics: [], data: [], count: 0 })).toContain("No rows");
  });
});

describe("Evaluations panel", () => {
  afterEach(() => vi.unstubAllGlobals());

  it("renders what the server pooled and asks again, filtered, when a filter changes", async () => {
    const calls: string[] = [];
    vi.stubGlobal("fetch", async (url: string) => {
      calls.push(url);
      const body = url.startsWith("/api/evaluations/filters")
        ? { policy: ["random", "wrinkle"], fabric: ["I", "II"], tier: ["buckles"], shape: ["circle", "square"], stored_rows: 4 }
        : url.startsWith("/api/evaluations/table2")
          ? { data: [{ policy: "wrinkle", ...figures({ trials: url.includes("fabric=II") ? 1 : 2 }) }], count: 1 }
          : { fabrics: url.includes("fabric=II") ? ["II"] : ["I", "II"], data: [], count: 0 };
      return new Response(JSON.stringify(body), { status: 200, headers: { "content-type": "application/json" } });
    });
    const section = document.createElement("section");
    const panel = new Evaluations(section);
    await panel.load();
    expect(calls).toEqual(["/api/evaluations/filters", "/api/evaluations/table2", "/api/evaluations/by-fabric"]);
    expect([...section.querySelectorAll("#filter-fabric option")].map((o) => o.textContent)).toEqual(["all", "I", "II"]);
    expect(section.querySelector("#table2 td.trials")!.textContent).toBe("2");
    expect(section.querySelector("#evaluations-status")!.textContent).toContain("4 stored rows");
    expect([...section.querySelectorAll("#by-fabric th[data-fabric]")].map((th) => th.textContent)).toEqual(["I", "II"]);

    calls.length = 0;
    const sel = section.querySelector<HTMLSelectElement>("#filter-fabric")!;
    sel.value = "II";
    await panel.refresh();
    expect(calls).toEqual(["/api/evaluations/table2?fabric=II", "/api/evaluations/by-fabric?fabric=II"]);
    expect(section.querySelector("#table2 td.trials")!.textContent).toBe("1");
    expect([...section.querySelectorAll("#by-fabric th[data-fabric]")].map((th) => th.textContent)).toEqual(["II"]);

    calls.length = 0;
    expect([...section.querySelectorAll("#filter-shape option")].map((o) => o.textContent)).toEqual(["all", "circle", "square"]);
    const shape = section.querySelector<HTMLSelectElement>("#filter-shape")!;
    shape.value = "circle";
    shape.dispatchEvent(new Event("change"));
    await vi.waitFor(() => expect(calls).toEqual(["/api/evaluations/table2?fabric=II&shape=circle", "/api/evaluations/by-fabric?fabric=II&shape=circle"]));
  });

  it("drops an answer overtaken by a later change", async () => {
    const held: (() => void)[] = [];
    vi.stubGlobal("fetch", async (url: string) => {
      const slow = !url.includes("tier=");
      if (slow) await new Promise<void>((r) => held.push(r));
      const body = url.includes("by-fabric") ? { fabrics: [], data: [], count: 0 } : { data: [{ policy: slow ? "old" : "new", ...figures() }], count: 1 };
      return new Response(JSON.stringify(body), { status: 200, headers: { "content-type": "application/json" } });
    });
    const section = document.createElement("section");
    const panel = new Evaluations(section);
    const first = panel.refresh();
    const tier = section.querySelector<HTMLSelectElement>("#filter-tier")!;
    tier.innerHTML = `<option value="all">all</option><option value="corner">corner</option>`;
    tier.value = "corner";
    await panel.refresh();
    expect(section.querySelector("#table2 td.policy")!.textContent).toBe("new");
    await vi.waitFor(() => expect(held).toHaveLength(2));
    for (const r of held) r();
    await first;
    expect(section.querySelector("#table2 td.policy")!.textContent).toBe("new");
  });
});
