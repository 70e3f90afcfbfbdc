import { describe, expect, it } from "vitest";
import { chooseWorker, NO_VIEWER, replayLabel, workerLabel } from "./viewer";
import type { WorkerPublic } from "./types";

function w(id: string, over: Partial<WorkerPublic> = {}): WorkerPublic {
  return {
    id, host: "cell", pid: 1, started_at: "2025-01-01T00:00:00+00:00", heartbeat_at: "2025-01-01T00:00:00+00:00", job_id: null, job_internal: false,
    viewer_url: `http://cell:7000/`, viewer_path: `/viewer/${id}/`, alive: true, ...over,
  };
}

describe("chooseWorker", () => {
  const workers = [w("a"), w("b", { job_id: 7 }), w("c", { job_id: 8, viewer_path: null }), w("d", { job_id: 9, alive: false })];

  it("takes the worker running the selected job", () => {
    expect(chooseWorker(workers, 7)?.id).toBe("b");
    expect(chooseWorker(workers, 7, "a")?.id).toBe("b");
  });

  it("falls back to an alive worker with a viewer when the job's worker has none or is dead", () => {
    expect(chooseWorker(workers, 8)?.id).toBe("a");
    expect(chooseWorker(workers, 9)?.id).toBe("a");
    expect(chooseWorker(workers, null)?.id).toBe("a");
  });

  it("keeps the worker already shown rather than hopping between fallbacks", () => {
    expect(chooseWorker(workers, 123, "b")?.id).toBe("b");
    expect(chooseWorker(workers, 123, "d")?.id).toBe("a"); // dead: not kept
  });

  it("finds none when no alive worker has a viewer", () => {
    expect(chooseWorker([w("x", { viewer_path: null }), w("y", { alive: false })], null)).toBeNull();
    expect(chooseWorker([], 1)).toBeNull();
  });
});

describe("labels", () => {
  it("names the worker and its job", () => {
    expect(workerLabel(w("b", { job_id: 7 }))).toBe("Worker b (running job 7)");
    expect(workerLabel(w("a"))).toBe("Worker a (idle)");
    // an executed label's job is not in the jobs table: no job number to look for there
    expect(workerLabel(w("c", { job_id: 57, job_internal: true }))).toBe("Worker c (executing a demonstrator's label)");
    expect(workerLabel(null)).toBe(NO_VIEWER);
    expect(replayLabel(5, 2)).toBe("Replaying trial 5 step 2");
    expect(replayLabel(5, null)).toBe("Replaying trial 5");
  });
});
