// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import { STOP_REASON, StopButton, stopSummary } from "./stop";
import type { CellStopPublic } from "./types";

const stop = (over: Partial<CellStopPublic> = {}): CellStopPublic => ({
  id: 1, created_at: "2026-12-20T10:00:00+00:00", created_by: "sam", reason: STOP_REASON,
  worker_id: null, workers: ["a", "b"], acks: [], ...over,
});

describe("stopSummary", () => {
  it("says whom the stop reached and who sent it", () => {
    expect(stopSummary(stop())).toMatch(/^Stop sent to 2 workers by sam at \d{4}-/);
    expect(stopSummary(stop({ workers: ["a"] }))).toMatch(/^Stop sent to 1 worker by sam/);
    expect(stopSummary(stop({ workers: [] }))).toMatch(/^Stop sent to no running worker/);
    expect(stopSummary(stop({ worker_id: "a", workers: ["a"] }))).toMatch(/^Stop sent to worker a/);
  });
});

describe("StopButton", () => {
  afterEach(() => vi.unstubAllGlobals());

  it("posts the stop and shows the answer, or the refusal", async () => {
    document.body.innerHTML = `<button id="b"></button><p id="s"></p>`;
    const calls: [string, string][] = [];
    let answer = new Response(JSON.stringify(stop()), { status: 202 });
    vi.stubGlobal("fetch", async (url: string, init: RequestInit) => {
      calls.push([url, String(init.body)]);
      return answer;
    });
    const button = new StopButton(document.querySelector("#b")!, document.querySelector("#s")!);
    await button.stop();
    expect(calls[0][0]).toBe("/api/cells/stop");
    expect(JSON.parse(calls[0][1])).toEqual({ reason: STOP_REASON });
    expect(document.querySelector("#s")!.textContent).toMatch(/^Stop sent to 2 workers by sam/);
    answer = new Response(JSON.stringify({ detail: "this needs a supervisor or admin key" }), { status: 403 });
    await button.stop();
    expect(document.querySelector("#s")!.textContent).toBe("Stop: this needs a supervisor or admin key");
    expect(document.querySelector("#s")!.classList.contains("error")).toBe(true);
  });
});
