// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import type { StreamOptions } from "./events";
import type { JobPublic, StepPublic, TrialPublic, UiConfig } from "./types";

// The job's event stream, driven by the test.
const streams: StreamOptions[] = [];
vi.mock("./events", () => ({
  openStream: (_path: string, opts: StreamOptions) => {
    streams.push(opts);
    return () => undefined;
  },
}));
vi.mock("./charts", () => ({ colour: () => "#fff", lineChart: () => null }));
vi.mock("./stepdraw", () => ({ drawStepImage: async () => undefined }));

const { TrialView } = await import("./trialview");

const cfg = { image_size: 256 } as UiConfig;

function job(over: Partial<JobPublic> = {}): JobPublic {
  return {
    id: 5, kind: "flatten", params: {}, status: "running", priority: 0, created_at: "", started_at: null,
    finished_at: null, progress_done: 0, progress_total: 3, error: null, cancel_requested: false, worker_id: "w",
    result: null, parent_id: null, ...over,
  } as JobPublic;
}

function trial(id: number, index: number, over: Partial<TrialPublic> = {}): TrialPublic {
  return {
    id, job_id: 5, index, policy: "random", policy_version: "1", fabric: "I", tier: "buckles", shape: "square", seed: index,
    status: "running", success: null, operations: 0, initial_coverage: 0.6, final_coverage: null, ...over,
  };
}

function step(id: number): StepPublic {
  return {
    id, index: 0, status: "ok", coverage_before: 0.6, coverage_after: 0.7, action_px: [1, 2, 3, 4], action_table_m: null,
    noise_px: null, reward: 0.2, peak_force_n: 2, travel_m: 0.1, stop_reason: "force", error: null, timings_s: null,
    before_url: `/b${id}.png`, after_url: `/a${id}.png`, replay: true,
  };
}

function json(body: unknown): Response {
  return new Response(JSON.stringify(body), { status: 200, headers: { "content-type": "application/json" } });
}

const settle = () => new Promise((r) => setTimeout(r, 60));

/** The API's trial list and each trial (without steps), as the view fetches them. */
function serveTrials(trials: () => TrialPublic[]): void {
  vi.stubGlobal("fetch", async (url: string) => {
    const all = trials();
    if (url.endsWith("/trials")) return json({ data: all, count: all.length });
    const id = Number(url.split("/").pop());
    return json({ ...all.find((t) => t.id === id), steps: [] });
  });
}

describe("TrialView following a live job", () => {
  afterEach(() => {
    vi.unstubAllGlobals();
    streams.length = 0;
  });

  it("stays on the trial a replay was asked for, instead of moving on to the next live one", async () => {
    let trials = [trial(11, 0)];
    serveTrials(() => trials);
    const section = document.createElement("section");
    document.body.append(section);
    const replays: [number, number | null][] = [];
    const view = new TrialView(section, cfg, (t, s) => replays.push([t, s]));
    view.setJob(job());
    const stream = streams[0];
    stream.onEvent!("step", { ...step(1), trial_id: 11, trial_index: 0, step_id: 1 });
    await settle();
    const detail = section.querySelector<HTMLElement>("#trial-detail")!;
    expect(detail.dataset.trial).toBe("11");
    const whole = section.querySelector<HTMLButtonElement>("#replay-trial")!;
    expect(whole.hidden).toBe(false);
    expect(section.querySelector<HTMLButtonElement>("#follow")!.hidden).toBe(true); // following

    whole.click();
    expect(replays).toEqual([[11, null]]);
    expect(section.querySelector<HTMLButtonElement>("#follow")!.hidden).toBe(false); // "Follow live" is offered

    // The next trial starts: the panel keeps the replayed trial and its button.
    trials = [trial(11, 0), trial(12, 1)];
    stream.onEvent!("step", { ...step(2), trial_id: 12, trial_index: 1, step_id: 2 });
    await settle();
    expect(detail.dataset.trial).toBe("11");
    expect(section.querySelector<HTMLButtonElement>("#replay-trial")!.hidden).toBe(false);
    view.destroy();
    section.remove();
  });
});

describe("TrialView of a finished job", () => {
  const shown: { section: HTMLElement; view: InstanceType<typeof TrialView> }[] = [];
  afterEach(() => {
    for (const { section, view } of shown.splice(0)) {
      view.destroy();
      section.remove();
    }
    vi.unstubAllGlobals();
    streams.length = 0;
  });

  async function show(trials: TrialPublic[]): Promise<HTMLElement> {
    serveTrials(() => trials);
    const section = document.createElement("section");
    document.body.append(section);
    const view = new TrialView(section, cfg, () => undefined);
    shown.push({ section, view });
    view.setJob(job({ status: "succeeded" }));
    await settle();
    return section;
  }

  it("names the cut piece beside the tier, and only when it is not the square", async () => {
    const section = await show([
      trial(21, 0, { status: "done" }),
      trial(22, 1, { status: "done", shape: "circle" }),
    ]);
    const tier = (id: number) => section.querySelector(`#trials tr[data-trial-id="${id}"] td.tier`)!.textContent;
    expect(tier(21)).toBe("buckles");
    expect(tier(22)).toBe("buckles · circle");
    const title = () => section.querySelector(".trial-title")!.textContent;
    expect(title()).toBe("Trial 21 · random · fabric I · buckles · seed 0");
    section.querySelector<HTMLElement>('#trials tr[data-trial-id="22"] td.tier')!.click();
    expect(title()).toBe("Trial 22 · random · fabric I · buckles · circle · seed 1");
  });

  it("says a trial stopped to do no harm was stopped, not refused by perception", async () => {
    const section = await show([
      trial(31, 0, { status: "stopped", refusal: "stopped: 2 operations in a row lost coverage (0.75 → 0.72 → 0.69)" }),
    ]);
    const line = section.querySelector<HTMLElement>(".trial-refusal")!;
    expect(line.hidden).toBe(false);
    expect(line.textContent).toBe("Stopped to do no harm: 2 operations in a row lost coverage (0.75 → 0.72 → 0.69)");
    expect(line.title).not.toMatch(/perception/i);
    expect(section.querySelector('#trials tr[data-trial-id="31"] td.status')!.textContent).toBe("stopped");
  });
});
