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

/** What each network's chart shows, for people (the API's network keys are internal). */
const NETWORK_LABELS: Record<string, string> = {
  pn: "Proposal network (PN)",
  an: "Action network (AN)",
  critic: "Critic, training",
  critic_val: "Critic, validation",
  actor: "Actor (PN and AN fine-tuned by the critic)",
};

/** The metrics' keys as the training code logs them, in words. */
const METRIC_LABELS: Record<string, string> = {
  train_loss: "training loss",
  val_loss: "validation loss",
  val_mse: "validation error (MSE)",
  val_outside: "validation: share of points off the fabric",
  critic_loss: "critic loss",
  mean_q: "mean predicted reward (Q)",
  batch_reward: "mean reward of the batch",
  val_spearman: "rank correlation with the reward",
  val_within_spearman: "rank correlation within a state",
  val_regret: "regret of the critic's choice",
  actor_loss: "actor loss",
  imitation: "imitation loss",
  q_actor: "predicted reward of the actor's pair",
  pn_anchor: "PN anchor loss",
  pn_imitation: "PN imitation loss",
};

/** A policy's summary, in words; the keys left out name build-time internals (the names a
 * shipped policy was trained under, which do not exist in this deployment). */
const SUMMARY_LABELS: Record<string, string> = {
  parent: "trained from",
  samples: "labelled samples",
  seconds: "training time (s)",
  val_mse: "validation error (MSE)",
  val_outside: "validation: share of points off the fabric",
  pn_val_loss: "PN validation loss",
  pn_from: "PN reused from",
  anchored_states: "share of anchored states",
  pretrain_val_spearman: "critic rank correlation after pre-training",
  val_spearman: "critic rank correlation with the reward",
  val_within_spearman: "critic rank correlation within a state",
  val_regret: "regret of the critic's choice",
  train_tuples: "training tuples",
  val_tuples: "validation tuples",
  pretrain_iterations: "pre-training iterations",
  joint_iterations: "joint fine-tuning iterations",
  shipped: "shipped as",
};
const SUMMARY_HIDDEN = new Set(["trained_as", "trained_parent", "dataset"]);

/** Words for a key nobody named yet: "val_top_k" → "val top k". */
function words(key: string): string {
  return key.replace(/_/g, " ");
}

export function networkLabel(network: string): string {
  return NETWORK_LABELS[network] ?? words(network).toUpperCase();
}

export function metricLabel(name: string): string {
  return METRIC_LABELS[name] ?? words(name);
}

function summaryValue(v: unknown): string | null {
  if (v === null || v === undefined) return null;
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
  if (typeof v === "object" && !Array.isArray(v)) {
    // {train: 956, val: 106}, {pn: 1602.4, an: 603.1}: "train 956 · val 106"
    const parts = Object.entries(v as Record<string, unknown>)
      .filter(([, x]) => typeof x === "number" || typeof x === "string")
      .map(([k, x]) => `${k === "val" ? "validation" : words(k)} ${summaryValue(x)}`);
    return parts.length ? parts.join(" · ") : null;
  }
  return typeof v === "string" || typeof v === "boolean" ? String(v) : null;
}

/** A policy's summary as (label, value) rows for people: known keys in words, internal ones
 * left out, nested counts flattened, nulls dropped. */
export function summaryRows(summary: Record<string, unknown> | null): { key: string; label: string; value: string }[] {
  return Object.entries(summary ?? {})
    .filter(([k]) => !SUMMARY_HIDDEN.has(k))
    .map(([k, v]) => ({ key: k, label: SUMMARY_LABELS[k] ?? words(k), value: summaryValue(v) }))
    .filter((r): r is { key: string; label: string; value: string } => r.value !== null);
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
    dl.innerHTML = summaryRows(summary)
      .map((r) => `<div data-key="${esc(r.key)}"><dt>${esc(r.label)}</dt><dd>${esc(r.value)}</dd></div>`)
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
            .map((s) => `<figure class="curve" data-network="${esc(s.network)}"><figcaption>${esc(networkLabel(s.network))}</figcaption><div class="chart-box"><canvas></canvas></div></figure>`)
            .join("")
        : `<p class="muted">No training metrics recorded for ${esc(name)}</p>`;
      series.forEach((s, i) => {
        const canvas = holder.querySelectorAll<HTMLCanvasElement>("figure.curve canvas")[i];
        const chart = lineChart(
          canvas,
          s.metrics.map((m, k) => ({ label: metricLabel(m.name), data: m.points, borderColor: colour(k), backgroundColor: colour(k) })),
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
