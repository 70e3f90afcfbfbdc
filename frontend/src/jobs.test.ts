// @vitest-environment jsdom
import { describe, expect, it } from "vitest";
import { JobStore, jobSummary, pickJob, progressText } from "./jobs";
import type { JobPublic } from "./types";

function job(id: number, over: Partial<JobPublic> = {}): JobPublic {
  return {
    id, kind: "flatten", params: { policy: "wrinkle", trials: 4, fabric: "I", tier: "buckles" },
    status: "queued", priority: 0, progress_done: 0, progress_total: 4, error: null, attempts: 0,
    cancel_requested: false, worker_id: null, created_at: "2025-01-01T00:00:00+00:00",
    started_at: null, finished_at: null, result: null, shards: 0, ...over,
  };
}

describe("JobStore", () => {
  it("upserts by id and lists newest first", () => {
    const s = new JobStore();
    s.applySnapshot([job(2), job(1)], s.beginSnapshot());
    expect(s.applyEvent(job(3))).toBe(true); // a new job goes on top
    expect(s.applyEvent(job(1, { status: "running", progress_done: 1 }))).toBe(true);
    expect(s.list().map((j) => j.id)).toEqual([3, 2, 1]);
    expect(s.get(1)?.status).toBe("running");
    expect(s.list(2).map((j) => j.id)).toEqual([3, 2]);
  });

  it("says when an event changes nothing", () => {
    const s = new JobStore();
    s.applyEvent(job(1));
    expect(s.applyEvent(job(1))).toBe(false);
    expect(s.applyEvent(job(1, { progress_done: 2 }))).toBe(true);
  });

  it("keeps an event that arrived while a snapshot was on its way", () => {
    const s = new JobStore();
    s.applyEvent(job(1));
    const token = s.beginSnapshot();
    s.applyEvent(job(1, { status: "succeeded", progress_done: 4 })); // newer than the snapshot
    s.applySnapshot([job(1, { status: "running", progress_done: 3 }), job(5)], token);
    expect(s.get(1)?.status).toBe("succeeded");
    expect(s.get(5)).toBeDefined();
    // a later snapshot, asked after that event, does overwrite
    s.applySnapshot([job(1, { status: "failed" })], s.beginSnapshot());
    expect(s.get(1)?.status).toBe("failed");
  });
});

describe("pickJob", () => {
  const jobs = [job(1, { status: "succeeded" }), job(2, { status: "running" }), job(3), job(4, { status: "running" })];

  it("starts on the newest running job, else the newest job", () => {
    expect(pickJob(jobs, null)).toEqual({ id: 4, manual: false });
    expect(pickJob([job(1, { status: "failed" }), job(2, { status: "succeeded" })], null)).toEqual({ id: 2, manual: false });
    expect(pickJob([], null)).toBeNull();
  });

  it("keeps a clicked job even when another starts running", () => {
    expect(pickJob(jobs, { id: 1, manual: true })).toEqual({ id: 1, manual: true });
  });

  it("follows a job that starts running unless a row was clicked, and keeps a finished one", () => {
    expect(pickJob(jobs, { id: 1, manual: false })).toEqual({ id: 4, manual: false });
    const done = [job(1, { status: "succeeded" }), job(2, { status: "succeeded" }), job(3)];
    expect(pickJob(done, { id: 1, manual: false })).toEqual({ id: 1, manual: false });
  });
});

describe("cells", () => {
  it("writes progress as DONE/TOTAL", () => {
    expect(progressText(job(1, { progress_done: 3, progress_total: 10 }))).toBe("3/10");
  });

  it("summarises policies and fabrics from the params", () => {
    expect(jobSummary(job(1))).toBe("wrinkle · I · buckles · 4 trials");
    expect(jobSummary({ kind: "evaluate", params: { policies: ["random", "learned/pa@1"], fabrics: ["I", "III"], tier: "corner", seed_list: "table2", seeds: null } }))
      .toBe("random, learned/pa@1 · I, III · corner · seeds table2");
    expect(jobSummary({ kind: "generate", params: { count: 50, fabric: "II", tier: "buckles" } })).toBe("II · buckles · 50 images");
    expect(jobSummary({ kind: "flatten", params: { policy: "wrinkle", trials: 4, fabric: "I", tier: "buckles", shape: "circle" } }))
      .toBe("wrinkle · I · buckles · circle · 4 trials");
    expect(jobSummary({ kind: "flatten", params: { policy: "wrinkle", trials: 4, fabric: "I", tier: "buckles", shape: "square" } }))
      .toBe("wrinkle · I · buckles · 4 trials"); // the paper's square reads as before
    expect(jobSummary({ kind: "evaluate", params: { policies: ["random"], fabrics: ["I"], tier: "crumpled", shape: "shirt-front", seed_list: "table2" } }))
      .toBe("random · I · crumpled · shirt-front · seeds table2");
    expect(jobSummary({ kind: "train", params: { name: "pa", sources: ["human"], pn_epochs: 5, an_epochs: 6 } }))
      .toBe("learned/pa · human · PN 5 + AN 6 epochs");
  });
});

describe("job rows", () => {
  it("has a progress cell whose text is exactly DONE/TOTAL, beside a bar", async () => {
    const { fillRow, jobRow } = await import("./dashboard");
    const tr = jobRow();
    fillRow(tr, job(7, { status: "running", progress_done: 3, progress_total: 10 }));
    expect(tr.dataset.jobId).toBe("7");
    expect(tr.querySelector("td.progress")!.textContent).toBe("3/10");
    expect(tr.querySelector("td.status")!.textContent).toBe("running");
    const bar = tr.querySelector<HTMLProgressElement>("td.progress progress")!;
    expect([bar.value, bar.max]).toEqual([3, 10]);
    fillRow(tr, job(7, { status: "queued", progress_done: 0, progress_total: 0 }));
    expect(tr.querySelector("td.progress")!.textContent).toBe("0/0");
  });
});

describe("pickJob on a fresh page", () => {
  it("opens on the newest job with trials rather than a newer one without", () => {
    const jobs = [job(7, { kind: "generate", status: "succeeded" }), job(5, { status: "succeeded" }), job(3, { status: "succeeded" })];
    expect(pickJob(jobs, null, 5)).toEqual({ id: 5, manual: false });
    expect(pickJob(jobs, null, null)).toEqual({ id: 7, manual: false }); // none has trials
    expect(pickJob([...jobs, job(8, { status: "running", kind: "generate" })], null, 5)).toEqual({ id: 8, manual: false }); // live wins
    expect(pickJob(jobs, { id: 3, manual: false }, 5)).toEqual({ id: 3, manual: false }); // the one shown stays
  });
});

describe("shards", () => {
  it("leaves a shard's events out: its job's row stands for it, and a shard is never picked", () => {
    const s = new JobStore();
    s.applySnapshot([job(7, { status: "running" })], s.beginSnapshot());
    expect(s.applyEvent(job(9, { status: "running", parent_id: 7 }))).toBe(false);
    expect(s.list().map((j) => j.id)).toEqual([7]);
    expect(pickJob(s.list(), null)).toEqual({ id: 7, manual: false });
  });
});
