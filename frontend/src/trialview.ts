// The trial view: the selected job's trials, one trial's steps (before/after images with the
// chosen points), followed live over the job's event stream while it runs.
import type { Chart } from "chart.js";
import { getJson } from "./api";
import { colour, lineChart } from "./charts";
import { openStream } from "./events";
import { coverageOf, coveragePct, errorMessage, esc, num, startText } from "./html";
import { isActive, progressText } from "./jobs";
import { applyOutlineShown, isStopped, outlineShown, outlineSvg, refusalText, refusalTitle, setOutlineShown } from "./outline";
import { drawStepImage } from "./stepdraw";
import type { JobPublic, ListOf, ProgressEvent, StepEvent, StepPublic, TrialPublic, TrialWithSteps, UiConfig } from "./types";

type ReplayFn = (trialId: number, stepIndex: number | null) => void;

/** Steps by trial, merged from the event stream and GET /api/trials/{id}; once written, a step never changes. */
export class StepCache {
  private byTrial = new Map<number, Map<number, StepPublic>>();
  private newest: { trialId: number; stepId: number } | null = null;

  add(trialId: number, step: StepPublic): boolean {
    const steps = this.byTrial.get(trialId) ?? new Map<number, StepPublic>();
    this.byTrial.set(trialId, steps);
    const fresh = !steps.has(step.id);
    if (fresh) steps.set(step.id, step);
    if (!this.newest || step.id > this.newest.stepId) this.newest = { trialId, stepId: step.id };
    return fresh;
  }

  /** A trial's steps in operation order. */
  steps(trialId: number): StepPublic[] {
    return [...(this.byTrial.get(trialId)?.values() ?? [])].sort((a, b) => a.index - b.index || a.id - b.id);
  }

  /** Steps seen so far, all trials together (changes whenever a step arrives). */
  get size(): number {
    let n = 0;
    for (const steps of this.byTrial.values()) n += steps.size;
    return n;
  }

  /** The trial of the newest step seen (the one a live view shows). */
  newestTrial(): number | null {
    return this.newest?.trialId ?? null;
  }
}

/** A step event's data as a StepPublic (the stream adds trial_id, trial_index and step_id). */
export function stepFromEvent(ev: StepEvent): { trialId: number; step: StepPublic } {
  const { trial_id, trial_index: _index, step_id, ...rest } = ev;
  return { trialId: trial_id, step: { ...rest, id: rest.id ?? step_id } };
}

/** What a job of a kind without trials does instead (the panel says so in place of an empty
 * trials table); a kind not named here is shown with its trials. */
const NO_TRIALS: Record<string, string> = {
  generate: "it renders simulated fabrics into the labelling queue",
  "label-oracle": "it renders simulated fabrics and the simulation oracle labels them",
  train: "it trains a policy: its losses are under Training curves once it ends",
  rl: "it trains a policy from collect jobs' trials: its curves are under Training curves",
  "execute-label": "it executes one demonstrator's label on the simulated cell",
};

/** Whether jobs of this kind run trials (a trials table is worth showing). */
export function hasTrials(kind: string): boolean {
  return !(kind in NO_TRIALS);
}

/** The panel's line for a job without trials. */
export function noTrialsText(job: Pick<JobPublic, "id" | "kind">): string {
  return `Job ${job.id} (${job.kind}) runs no trials: ${NO_TRIALS[job.kind] ?? "nothing to show here"}.`;
}

function successText(t: TrialPublic): string {
  return t.success === null ? "–" : t.success ? "yes" : "no";
}

/** A trial's operation count and latest coverage, counting steps streamed since its row was read. */
export function liveTotals(t: TrialPublic, steps: StepPublic[]): { operations: number; coverage: number | null } {
  const last = steps[steps.length - 1];
  if (t.status !== "running" || steps.length <= t.operations) {
    return { operations: t.operations, coverage: t.final_coverage };
  }
  return { operations: steps.length, coverage: last?.coverage_after ?? null };
}

function trialRow(t: TrialPublic, shown: boolean, steps: StepPublic[]): string {
  const live = liveTotals(t, steps);
  return `<tr data-trial-id="${esc(t.id)}" data-status="${esc(t.status)}"${shown ? ' class="selected"' : ""}>
    <td class="trial-id" title="trial ${esc(t.index + 1)} of this job">${esc(t.id)}</td><td>${esc(t.policy)}</td><td>${esc(t.fabric)}</td><td class="tier">${esc(startText(t.tier, t.shape))}</td>
    <td>${esc(t.seed)}</td><td class="status">${esc(t.status)}</td><td class="operations">${esc(live.operations)}</td>
    <td class="coverage">${coveragePct(t.initial_coverage)} → ${coveragePct(live.coverage)}</td>
    <td class="success" data-success="${esc(t.success)}">${successText(t)}</td></tr>`;
}

/** A step's images on canvases the size of the server's images (`imagePx` a side). */
export function stepHtml(s: StepPublic, imagePx: number): string {
  const canvas = (cls: string) => `<canvas class="${cls}" width="${imagePx}" height="${imagePx}"></canvas>`;
  const after = s.after_url
    ? `<figure>${canvas("after")}<figcaption>after</figcaption></figure>`
    : `<figure class="no-after"><div class="step-failed"><strong>${esc(s.status)}</strong>
        <p>stop: <span class="stop-reason">${esc(s.stop_reason)}</span></p>
        ${s.error ? `<p class="step-error">${esc(s.error)}</p>` : ""}</div><figcaption>no after image</figcaption></figure>`;
  return `<div class="step" data-step-id="${esc(s.id)}" data-index="${esc(s.index)}" data-status="${esc(s.status)}">
    <div class="step-images"><figure><div class="img-wrap">${canvas("before")}${outlineSvg(s.outline, imagePx, imagePx)}</div><figcaption>before</figcaption></figure>${after}</div>
    <dl class="step-facts">
      <dt>Operation</dt><dd class="index">${esc(s.index)} <span class="step-status">${esc(s.status)}</span></dd>
      <dt>Coverage</dt><dd class="coverage">${coveragePct(s.coverage_before)} → ${coveragePct(s.coverage_after)}</dd>
      <dt>Reward</dt><dd class="reward">${num(s.reward, 3)}</dd>
      <dt>Peak force</dt><dd class="force">${s.peak_force_n === null ? "–" : `${num(s.peak_force_n, 1)} N`}</dd>
      <dt>Stop</dt><dd class="stop-reason">${esc(s.stop_reason)}</dd>
      ${s.error && s.after_url ? `<dt>Error</dt><dd class="step-error">${esc(s.error)}</dd>` : ""}
      ${s.outline_note ? `<dt>Outline</dt><dd class="step-outline-note warning" title="perception acted on this outline: check it against the before image">${esc(s.outline_note)}</dd>` : ""}
      ${s.refusal ? `<dt>${isStopped(s.refusal) ? "Stopped" : "Refused"}</dt><dd class="step-refusal warning" title="${isStopped(s.refusal) ? "the trial was stopped here to do no harm" : "perception would not act on the after image: the trial stopped there"}">${esc(s.refusal)}</dd>` : ""}
    </dl>
    ${s.replay ? `<button type="button" class="replay" data-step-id="${esc(s.id)}" data-step-index="${esc(s.index)}">Replay in 3D</button>` : ""}
  </div>`;
}

export class TrialView {
  private job: JobPublic | null = null;
  private progress: ProgressEvent | null = null;
  private trials: TrialPublic[] = [];
  private trialsLoaded = false;
  private cache = new StepCache();
  private fetched = new Set<number>();
  private shown: number | null = null;
  private rendered: number | null = null; // the trial the detail pane was built for
  private following = false;
  private ended = false;
  private close: (() => void) | null = null;
  private gen = 0;
  private renderTimer = 0;
  private trialsTimer = 0;
  private chart: Chart<"line", { x: number; y: number }[]> | null = null;
  private stepEls = new Map<number, HTMLElement>();
  private trialsVersion = 0;
  private trialsDrawn = "";
  private readonly el: {
    job: HTMLElement; progress: HTMLElement; follow: HTMLButtonElement; live: HTMLElement;
    wrap: HTMLElement; tbody: HTMLElement; detail: HTMLElement;
  };

  constructor(
    private readonly section: HTMLElement,
    private readonly cfg: UiConfig,
    private readonly onReplay: ReplayFn,
  ) {
    section.innerHTML = `
      <div class="section-head">
        <h2>Trial view <span id="trial-job" class="muted"></span></h2>
        <span id="trial-live" class="live" hidden>live</span>
        <button id="follow" type="button" hidden>Follow live</button>
      </div>
      <p id="trial-progress" class="muted"></p>
      <div class="table-wrap trials-wrap">
        <table id="trials">
          <thead><tr><th title="the trial's number, as replays and the 3D viewer name it">Trial</th><th>Policy</th><th>Fabric</th><th title="the start's tier, and its cut piece when it is not the square">Tier</th><th>Seed</th><th>Status</th><th>Ops</th><th>Coverage</th><th>Success</th></tr></thead>
          <tbody></tbody>
        </table>
      </div>
      <div id="trial-detail"></div>`;
    const q = <T extends HTMLElement>(s: string) => section.querySelector<T>(s)!;
    this.el = {
      job: q("#trial-job"), progress: q("#trial-progress"), follow: q<HTMLButtonElement>("#follow"),
      live: q("#trial-live"), wrap: q(".trials-wrap"), tbody: q("#trials tbody"), detail: q("#trial-detail"),
    };
    this.el.tbody.addEventListener("click", (ev) => {
      const tr = (ev.target as HTMLElement).closest<HTMLElement>("tr[data-trial-id]");
      if (!tr) return;
      this.following = false;
      this.shown = Number(tr.dataset.trialId);
      this.render();
    });
    this.el.follow.addEventListener("click", () => {
      this.following = true;
      this.shown = this.cache.newestTrial() ?? this.lastTrial();
      this.render();
    });
    this.el.detail.addEventListener("change", (ev) => {
      const t = ev.target as HTMLInputElement;
      if (!t.classList.contains("trial-outline")) return;
      setOutlineShown(t.checked);
      applyOutlineShown(this.el.detail, t.checked);
    });
    this.el.detail.addEventListener("click", (ev) => {
      const b = (ev.target as HTMLElement).closest<HTMLButtonElement>("button.replay, button.replay-trial");
      if (!b || this.shown === null) return;
      // The panel stays on the trial being replayed: following a live job would move it on
      // to the next trial (and its buttons) within seconds. "Follow live" comes back.
      this.following = false;
      this.showHeader();
      this.onReplay(this.shown, b.classList.contains("replay") ? Number(b.dataset.stepIndex) : null);
    });
    this.setJob(null);
  }

  /** Show a job (null: none); the same job again only updates its status. */
  setJob(job: JobPublic | null): void {
    if (job && this.job && job.id === this.job.id) return this.updateJob(job);
    this.stop();
    const gen = ++this.gen;
    this.job = job;
    this.progress = null;
    this.trials = [];
    this.trialsLoaded = false;
    this.cache = new StepCache();
    this.fetched.clear();
    this.shown = null;
    this.rendered = null;
    this.ended = false;
    this.following = !!job && isActive(job);
    this.section.dataset.jobId = job ? String(job.id) : "";
    this.el.tbody.innerHTML = "";
    this.trialsDrawn = "";
    this.el.detail.innerHTML = "";
    this.destroyChart();
    this.stepEls.clear();
    this.showHeader();
    this.el.wrap.hidden = !!job && !hasTrials(job.kind);
    if (!job) {
      this.el.detail.innerHTML = `<p class="muted" id="trial-empty">No job selected</p>`;
      return;
    }
    if (isActive(job)) this.follow();
    if (!hasTrials(job.kind)) {
      this.el.detail.innerHTML = `<p class="muted" id="trial-empty">${esc(noTrialsText(job))}</p>`;
      return;
    }
    void this.loadTrials(gen);
  }

  stop(): void {
    this.close?.();
    this.close = null;
    window.clearTimeout(this.renderTimer);
    window.clearTimeout(this.trialsTimer);
    this.el.live.hidden = true;
  }

  destroy(): void {
    this.stop();
    this.gen++;
    this.destroyChart();
  }

  private updateJob(job: JobPublic): void {
    const was = this.job;
    this.job = job;
    this.progress = null; // the job row is at least as new
    if (isActive(job) && !this.close) {
      this.ended = false;
      if (!was || !isActive(was)) this.following = true;
      this.follow();
    }
    if (was && isActive(was) && !isActive(job)) this.scheduleTrials(0);
    this.showHeader();
  }

  private showHeader(): void {
    const j = this.job;
    this.el.job.textContent = j ? `job ${j.id} · ${j.kind}` : "";
    if (!j) {
      this.el.progress.textContent = "";
    } else {
      const status = this.progress?.status ?? j.status;
      const done = this.progress ? `${this.progress.done}/${this.progress.total}` : progressText(j);
      this.el.progress.textContent = `${status} · ${done}${j.error ? ` · ${j.error}` : ""}`;
      this.el.progress.dataset.status = status;
    }
    this.el.follow.hidden = !j || !isActive(j) || this.following;
  }

  private follow(): void {
    const job = this.job!;
    const gen = this.gen;
    this.close = openStream(`/api/jobs/${job.id}/events`, {
      reconnectOnClose: () => gen === this.gen && !this.ended,
      onState: (s, detail) => {
        if (gen !== this.gen) return;
        this.el.live.hidden = s === "closed";
        this.el.live.dataset.state = s;
        this.el.live.title = detail ?? "";
        if (s === "failed" || s === "closed") this.close = null;
      },
      onEvent: (event, data) => {
        if (gen !== this.gen) return;
        if (event === "step") this.onStep(data as StepEvent);
        else if (event === "progress") {
          this.progress = data as ProgressEvent;
          this.showHeader();
          this.scheduleTrials();
        } else if (event === "end") {
          this.ended = true;
          this.job = data as JobPublic;
          this.progress = null;
          this.following = false;
          this.fetched.clear(); // fetch the shown trial again for its final state
          this.showHeader();
          this.scheduleTrials(0);
        }
      },
    });
  }

  private onStep(ev: StepEvent): void {
    const { trialId, step } = stepFromEvent(ev);
    this.cache.add(trialId, step);
    if (!this.trials.some((t) => t.id === trialId)) this.scheduleTrials();
    if (this.following) this.shown = this.cache.newestTrial();
    if (this.following || trialId === this.shown) this.scheduleRender();
  }

  private lastTrial(): number | null {
    return this.trials.length ? this.trials[this.trials.length - 1].id : null;
  }

  private scheduleTrials(delay = 400): void {
    window.clearTimeout(this.trialsTimer);
    const gen = this.gen;
    this.trialsTimer = window.setTimeout(() => void this.loadTrials(gen), delay);
  }

  private scheduleRender(): void {
    if (this.renderTimer) return;
    this.renderTimer = window.setTimeout(() => {
      this.renderTimer = 0;
      this.render();
    }, 30);
  }

  private async loadTrials(gen: number): Promise<void> {
    const job = this.job;
    if (!job || !hasTrials(job.kind)) return;
    try {
      const res = await getJson<ListOf<TrialPublic>>(`/api/jobs/${job.id}/trials`);
      if (gen !== this.gen) return;
      this.trials = res.data;
      this.trialsVersion++;
      this.trialsLoaded = true;
      if (this.shown === null) this.shown = this.following ? (this.cache.newestTrial() ?? this.lastTrial()) : (this.trials[0]?.id ?? null);
      this.render();
    } catch (e) {
      if (gen === this.gen) this.el.detail.innerHTML = `<p class="error">${esc(errorMessage(e))}</p>`;
    }
  }

  private async fetchTrial(id: number): Promise<void> {
    const gen = this.gen;
    this.fetched.add(id);
    try {
      const t = await getJson<TrialWithSteps>(`/api/trials/${id}`);
      if (gen !== this.gen) return;
      for (const s of t.steps) this.cache.add(t.id, s);
      const { steps: _steps, ...trial } = t;
      const i = this.trials.findIndex((x) => x.id === id);
      if (i >= 0) this.trials[i] = trial;
      else this.trials = [...this.trials, trial].sort((a, b) => a.index - b.index);
      this.trialsVersion++;
      this.render();
    } catch (e) {
      this.fetched.delete(id);
      const box = this.el.detail.querySelector(".trial-error");
      if (gen === this.gen && this.shown === id && box) box.textContent = errorMessage(e);
    }
  }

  private render(): void {
    this.showHeader();
    this.renderTrials();
    this.renderDetail();
  }

  private renderTrials(): void {
    const key = `${this.trialsVersion}:${this.shown}:${this.cache.size}`;
    if (key === this.trialsDrawn) return;
    this.trialsDrawn = key;
    this.el.tbody.innerHTML = this.trials
      .map((t) => trialRow(t, t.id === this.shown, this.cache.steps(t.id)))
      .join("");
    const row = this.el.tbody.querySelector<HTMLElement>("tr.selected");
    if (row && this.following) {
      const r = row.getBoundingClientRect();
      const w = this.el.wrap.getBoundingClientRect();
      const head = this.el.wrap.querySelector("thead")?.getBoundingClientRect().height ?? 0;
      if (r.top < w.top + head || r.bottom > w.bottom) this.el.wrap.scrollTop += r.bottom - w.bottom + 4;
    }
  }

  private renderDetail(): void {
    const detail = this.el.detail;
    const id = this.shown;
    const trial = this.trials.find((t) => t.id === id);
    if (id === null) {
      this.destroyChart();
      this.rendered = null;
      const msg = !this.trialsLoaded ? "Loading…" : this.job && isActive(this.job) ? "No trials yet" : `Job ${this.job?.id} (${this.job?.kind}) has no trials`;
      detail.innerHTML = `<p class="muted" id="trial-empty">${esc(msg)}</p>`;
      return;
    }
    if (this.rendered !== id) {
      this.rendered = id;
      this.destroyChart();
      this.stepEls.clear();
      detail.dataset.trial = String(id);
      detail.innerHTML = `
        <div class="trial-head">
          <h3 class="trial-title"></h3>
          <span class="trial-outcome"></span>
          <label class="outline-toggle" title="the fabric mask perception found, on each before image"><input type="checkbox" class="trial-outline"${outlineShown() ? " checked" : ""} /> outline</label>
          <button type="button" class="replay-trial" id="replay-trial" hidden>Replay whole trial</button>
        </div>
        <p class="trial-error error"></p>
        <p class="trial-refusal warning" hidden></p>
        <div class="chart-box trial-chart"><canvas id="trial-chart"></canvas></div>
        <div id="steps" class="steps"></div>`;
    }
    if (!this.fetched.has(id)) void this.fetchTrial(id);
    const steps = this.cache.steps(id);
    detail.querySelector(".trial-title")!.textContent = trial
      ? `Trial ${trial.id} · ${trial.policy} · fabric ${trial.fabric} · ${startText(trial.tier, trial.shape)} · seed ${trial.seed}`
      : `Trial id ${id}`;
    const live = trial ? liveTotals(trial, steps) : null;
    detail.querySelector(".trial-outcome")!.textContent = trial && live
      ? `${trial.status} · ${live.operations} ops · ${coveragePct(trial.initial_coverage)} → ${coveragePct(live.coverage)}${trial.success === null ? "" : trial.success ? " · success" : " · no success"}`
      : "";
    detail.querySelector<HTMLElement>("#replay-trial")!.hidden = !steps.some((s) => s.replay);
    const refusal = detail.querySelector<HTMLElement>(".trial-refusal")!;
    refusal.textContent = refusalText(trial?.refusal);
    refusal.title = refusalTitle(trial?.refusal);
    refusal.hidden = !trial?.refusal;
    this.renderSteps(steps);
    this.renderChart(trial, steps);
  }

  private renderSteps(steps: StepPublic[]): void {
    const box = this.el.detail.querySelector<HTMLElement>("#steps")!;
    let prev: HTMLElement | null = null;
    for (const s of steps) {
      let el = this.stepEls.get(s.id);
      if (!el) {
        const tpl = document.createElement("template");
        tpl.innerHTML = stepHtml(s, this.cfg.image_size).trim();
        el = tpl.content.firstElementChild as HTMLElement;
        this.stepEls.set(s.id, el);
        void drawStepImage(el.querySelector<HTMLCanvasElement>("canvas.before")!, s.before_url, this.cfg, s.action_px);
        const after = el.querySelector<HTMLCanvasElement>("canvas.after");
        if (after && s.after_url) void drawStepImage(after, s.after_url, this.cfg);
      }
      const want: ChildNode | null = prev ? prev.nextSibling : box.firstChild;
      if (want !== el) box.insertBefore(el, want);
      prev = el;
    }
    if (!steps.length) box.innerHTML = `<p class="muted">No operations yet</p>`;
    else box.querySelector(":scope > p.muted")?.remove();
  }

  private renderChart(trial: TrialPublic | undefined, steps: StepPublic[]): void {
    const coverage = [
      ...(trial ? [{ x: 0, y: coverageOf(trial.initial_coverage)! * 100 }] : []),
      ...steps.filter((s) => s.coverage_after !== null).map((s) => ({ x: s.index + 1, y: coverageOf(s.coverage_after)! * 100 })),
    ];
    const reward = steps.filter((s) => s.reward !== null).map((s) => ({ x: s.index + 1, y: s.reward! }));
    if (this.chart) {
      this.chart.data.datasets[0].data = coverage;
      this.chart.data.datasets[1].data = reward;
      this.chart.update();
      return;
    }
    const canvas = this.el.detail.querySelector<HTMLCanvasElement>("#trial-chart");
    if (!canvas) return;
    this.chart = lineChart(
      canvas,
      [
        { label: "coverage %", data: coverage, borderColor: colour(0), backgroundColor: colour(0), yAxisID: "y" },
        { label: "reward", data: reward, borderColor: colour(1), backgroundColor: colour(1), yAxisID: "y1" },
      ],
      { xTitle: "operation", yTitle: "coverage %", y1Title: "reward" },
    );
  }

  private destroyChart(): void {
    this.chart?.destroy();
    this.chart = null;
  }
}
