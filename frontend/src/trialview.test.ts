import { describe, expect, it } from "vitest";
import { coveragePct } from "./html";
import { hasTrials, liveTotals, noTrialsText, StepCache, stepFromEvent, stepHtml } from "./trialview";
import type { StepEvent, StepPublic } from "./types";

function step(id: number, index: number): StepPublic {
  return {
    id, index, status: "ok", coverage_before: 0.5, coverage_after: 0.6, action_px: [1, 2, 3, 4],
    action_table_m: null, noise_px: null, reward: 0.1, peak_force_n: 3, travel_m: 0.1, stop_reason: "force",
    error: null, timings_s: null, before_url: `/api/steps/${id}/before.png`, after_url: `/api/steps/${id}/after.png`,
    replay: false,
  };
}

describe("StepCache", () => {
  it("keeps each step once, in operation order, whether it came live or fetched", () => {
    const c = new StepCache();
    expect(c.add(10, step(5, 1))).toBe(true);
    expect(c.add(10, step(4, 0))).toBe(true);
    expect(c.add(10, step(5, 1))).toBe(false); // the stream replays from the start on reconnect
    expect(c.steps(10).map((s) => s.id)).toEqual([4, 5]);
    expect(c.steps(99)).toEqual([]);
  });

  it("knows the trial of the newest step, for following a running job", () => {
    const c = new StepCache();
    expect(c.newestTrial()).toBeNull();
    c.add(10, step(5, 1));
    c.add(11, step(6, 0));
    c.add(10, step(4, 0)); // an older step fetched later does not move the live view
    expect(c.newestTrial()).toBe(11);
  });
});

describe("stepFromEvent", () => {
  it("splits the stream's extra fields off the step", () => {
    const ev: StepEvent = { ...step(7, 2), trial_id: 3, trial_index: 0, step_id: 7 };
    const { trialId, step: s } = stepFromEvent(ev);
    expect(trialId).toBe(3);
    expect(s).toEqual(step(7, 2));
  });
});

describe("liveTotals", () => {
  const trial = {
    id: 7, job_id: 1, index: 0, policy: "random", policy_version: "1", fabric: "I", tier: "buckles", shape: "square",
    seed: 3, status: "running", success: null, operations: 0, initial_coverage: 0.7, final_coverage: null,
  };
  const steps = [
    { ...step(1, 0), coverage_after: 0.75 },
    { ...step(2, 1), coverage_after: 0.8 },
  ];

  it("counts the streamed steps of a running trial whose row is older", () => {
    expect(liveTotals(trial, steps)).toEqual({ operations: 2, coverage: 0.8 });
  });

  it("trusts the stored row once the trial is done", () => {
    const done = { ...trial, status: "done", operations: 2, final_coverage: 0.81 };
    expect(liveTotals(done, steps)).toEqual({ operations: 2, coverage: 0.81 });
  });
});

describe("coverage on screen", () => {
  it("is never above 100%, for steps stored before the core clamped it", () => {
    expect(coveragePct(1.008)).toBe("100.0%");
    expect(coveragePct(0.626)).toBe("62.6%");
    expect(coveragePct(-0.01)).toBe("0.0%");
    expect(coveragePct(null)).toBe("–");
    const html = stepHtml({ ...step(1, 0), coverage_before: 0.626, coverage_after: 1.008 }, 256);
    expect(html).toContain("62.6% → 100.0%");
    expect(html).not.toContain("100.8%");
  });
});

describe("kinds without trials", () => {
  it("gets a line saying what the job does instead of an empty trials table", () => {
    expect(hasTrials("flatten")).toBe(true);
    expect(hasTrials("evaluate")).toBe(true);
    expect(hasTrials("some-new-kind")).toBe(true); // shown with its trials until named here
    expect(hasTrials("generate")).toBe(false);
    expect(hasTrials("train")).toBe(false);
    expect(noTrialsText({ id: 4, kind: "generate" })).toBe(
      "Job 4 (generate) runs no trials: it renders simulated fabrics into the labelling queue.");
  });
});
