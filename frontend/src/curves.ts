// Training curves of the learned policies: one chart per network, one line per metric.
import type { Chart } from "chart.js";
import { getJson } from "./api";
import { colour, lineChart } from "./charts";
import { esc, errorMessage } from "./html";
import type { ListOf, MetricPoint, PolicyPublic } from "./types";

const NETWORK_ORDER = ["pn", "an", "critic"];

export interface Series {
  network: string;
  metrics: { name: string; points: { x: number; y: number }[] }[];
}

/** RL rounds log the critic and the actor per training iteration, the rest per epoch. */
const PER_ITERATION = new Set(["critic", "actor"]);

/** Metric points grouped by network (pn, an, critic, then others) and metric, by epoch. */
export function curveSeries(points: MetricPoint[]): Series[] {
  const nets = new Map<string, Map<string, { x: number; y: number }[]>>();
  for (const p of points) {
    if (!Number.isFinite(p.value)) continue;
    const metrics = nets.get(p.network) ?? new Map();
    nets.set(p.network, metrics);
    metrics.set(p.name, [...(metrics.get(p.name) ?? []), { x: p.epoch, y: p.value }]);
  }
  const rank = (n: string) => (NETWORK_ORDER.includes(n) ? NETWORK_ORDER.indexOf(n) : NETWORK_ORDER.length);
  return [...nets.keys()]
    .sort((a, b) => rank(a) - rank(b) || a.localeCompare(b))
    .map((network) => ({
      network,
      metrics: [...nets.get(network)!.entries()]
        .sort(([a], [b]) => a.localeCompare(b))
        .map(([name, pts]) => ({ name, points: pts.sort((a, b) => a.x - b.x) })),
    }));
}

/** The learned policies, newest last. */
export function learnedPolicies(policies: PolicyPublic[]): PolicyPublic[] {
  return policies.filter((p) => p.kind === "learned");
}

/** learned/pa@1 goes into the path as is; each segment is still encoded against odd names. */
export function metricsPath(name: string): string {
  const path = name.split("/").map((seg) => encodeURIComponent(seg).replace(/%40/g, "@")).join("/");
  return `/api/policies/${path}/metrics`;
}

export class Curves {
  private charts: Chart[] = [];
  private select!: HTMLSelectElement;
  private gen = 0;

  constructor(private readonly section: HTMLElement) {
    section.innerHTML = `<h2>Training curves</h2><div class="curves-body"><p class="muted">Loading…</p></div>`;
  }

  private get body(): HTMLElement {
    return this.section.querySelector(".curves-body")!;
  }

  async load(): Promise<void> {
    try {
      const res = await getJson<ListOf<PolicyPublic>>("/api/policies");
      this.showPolicies(learnedPolicies(res.data));
    } catch (e) {
      this.body.innerHTML = `<p class="error">${esc(errorMessage(e))}</p>`;
    }
  }

  private showPolicies(learned: PolicyPublic[]): void {
    const previous = this.select?.value;
    if (!learned.length) {
      this.destroy();
      this.body.innerHTML = `<p id="curves-empty" class="muted">No learned policies yet</p>`;
      return;
    }
    this.body.innerHTML = `
      <label>Policy <select id="curve-policy">${learned
        .map((p) => `<option value="${esc(p.name)}">${esc(p.name)}</option>`)
        .join("")}</select></label>
      <dl id="curve-summary" class="summary"></dl>
      <div id="curve-charts" class="curve-charts"></div>`;
    this.select = this.body.querySelector("#curve-policy")!;
    const names = learned.map((p) => p.name);
    this.select.value = previous && names.includes(previous) ? previous : names[names.length - 1];
    const show = () => {
      const p = learned.find((x) => x.name === this.select.value);
      this.showSummary(p?.summary ?? null);
      void this.showMetrics(this.select.value);
    };
    this.select.addEventListener("change", show);
    show();
  }

  private showSummary(summary: Record<string, unknown> | null): void {
    const dl = this.body.querySelector("#curve-summary")!;
    const entries = Object.entries(summary ?? {}).filter(([, v]) => v !== null && typeof v !== "object");
    dl.innerHTML = entries
      .map(([k, v]) => `<div><dt>${esc(k)}</dt><dd>${esc(typeof v === "number" && !Number.isInteger(v) ? v.toPrecision(4) : v)}</dd></div>`)
      .join("");
  }

  private async showMetrics(name: string): Promise<void> {
    const gen = ++this.gen;
    const holder = this.body.querySelector<HTMLElement>("#curve-charts")!;
    holder.dataset.policy = name;
    holder.dataset.loaded = "";
    try {
      const res = await getJson<ListOf<MetricPoint>>(metricsPath(name));
      if (gen !== this.gen) return;
      this.destroy();
      const series = curveSeries(res.data);
      holder.innerHTML = series.length
        ? series
            .map((s) => `<figure class="curve" data-network="${esc(s.network)}"><figcaption>${esc(s.network.toUpperCase())}</figcaption><div class="chart-box"><canvas></canvas></div></figure>`)
            .join("")
        : `<p class="muted">No training metrics recorded for ${esc(name)}</p>`;
      series.forEach((s, i) => {
        const canvas = holder.querySelectorAll<HTMLCanvasElement>("figure.curve canvas")[i];
        const chart = lineChart(
          canvas,
          s.metrics.map((m, k) => ({ label: m.name, data: m.points, borderColor: colour(k), backgroundColor: colour(k) })),
          { xTitle: PER_ITERATION.has(s.network) ? "iteration" : "epoch" },
        );
        if (chart) this.charts.push(chart);
      });
      holder.dataset.loaded = "1";
    } catch (e) {
      if (gen === this.gen) holder.innerHTML = `<p class="error">${esc(errorMessage(e))}</p>`;
    }
  }

  destroy(): void {
    for (const c of this.charts) c.destroy();
    this.charts = [];
  }
}
