// @vitest-environment jsdom
import { afterEach, describe, expect, it, vi } from "vitest";
import type { WorkerPublic } from "./types";
import { NO_VIEWER, Viewer, viewerSrc } from "./viewer";

function w(id: string, job_id: number | null): WorkerPublic {
  return { id, host: "cell", pid: 1, started_at: "", heartbeat_at: "", job_id, job_internal: false, viewer_url: null, viewer_path: `/viewer/${id}/`, alive: true };
}

function json(body: unknown, status = 200): Response {
  return new Response(JSON.stringify(body), { status, headers: { "content-type": "application/json" } });
}

function token(value: string, ttl = 600): Response {
  return json({ token: value, expires_at: "2030-01-01T00:00:00Z", expires_in_s: ttl });
}

describe("Viewer panel", () => {
  afterEach(() => {
    vi.unstubAllGlobals();
    vi.useRealTimers();
  });

  it("puts the token in the viewer's path, after the worker's", () => {
    expect(viewerSrc("/viewer/a/", "v1.ab12.99.x-y_z")).toBe("/viewer/a/t/v1.ab12.99.x-y_z/");
    expect(viewerSrc("/viewer/a", "t?k")).toBe("/viewer/a/t/t%3Fk/");
  });

  it("keeps the iframe while the same worker stays chosen, swaps it when another is", async () => {
    let workers = [w("a", 3)];
    const calls: string[] = [];
    vi.stubGlobal("fetch", async (url: string, init?: RequestInit) => {
      calls.push(`${init?.method ?? "GET"} ${url}`);
      if (url === "/api/viewer/session") return token("tok1");
      return json({ data: workers, count: workers.length });
    });
    const section = document.createElement("section");
    const v = new Viewer(section);
    await v.start();
    v.stop();
    expect(calls[0]).toBe("POST /api/viewer/session");
    const first = section.querySelector<HTMLIFrameElement>("iframe#viewer")!;
    expect(first.getAttribute("src")).toBe("/viewer/a/t/tok1/");
    // Sandboxed: scripts run, in an opaque origin (no allow-same-origin), away from the key.
    expect(first.getAttribute("sandbox")).toBe("allow-scripts");
    expect(section.querySelector("#viewer-status")!.textContent).toBe("Worker a (running job 3)");

    workers = [w("b", null), w("a", null)];
    await v.poll();
    expect(section.querySelector("iframe#viewer")).toBe(first); // not reloaded
    expect(section.querySelector("#viewer-status")!.textContent).toBe("Worker a (idle)");

    workers = [w("b", 9), w("a", null)];
    v.setJob(9);
    await v.poll();
    const second = section.querySelector<HTMLIFrameElement>("iframe#viewer")!;
    expect(second).not.toBe(first);
    expect(second.getAttribute("src")).toBe("/viewer/b/t/tok1/");
    expect(second.getAttribute("sandbox")).toBe("allow-scripts");
    expect(section.querySelectorAll("iframe")).toHaveLength(1);

    workers = [];
    await v.poll();
    expect(section.querySelector("iframe")).toBeNull();
    expect(section.querySelector("#viewer-status")!.textContent).toBe(NO_VIEWER);
  });

  it("asks the shown worker to replay and says so until its row says the replay ended, or shows the server's refusal", async () => {
    const bodies: unknown[] = [];
    let refuse = false;
    let replaying: { replay_trial_id: number; replay_step_index: number | null } | null = null;
    vi.stubGlobal("fetch", async (url: string, init?: RequestInit) => {
      if (url === "/api/workers") return json({ data: [{ ...w("a", 3), ...(replaying ?? {}) }], count: 1 });
      if (!refuse) replaying = { replay_trial_id: 5, replay_step_index: 2 }; // what the API writes
      bodies.push([url, JSON.parse(String(init?.body))]);
      return refuse ? json({ detail: "worker a is busy" }, 409) : json({ worker_id: "a", trial_id: 5, step_index: 2, frames: 30 }, 202);
    });
    const section = document.createElement("section");
    const v = new Viewer(section);
    await v.poll();
    await v.replay(5, 2);
    expect(bodies).toEqual([["/api/workers/a/replay", { trial_id: 5, step_index: 2 }]]);
    const status = section.querySelector("#viewer-status")!;
    expect(status.textContent).toBe("Replaying trial 5 step 2");
    await v.poll(); // the worker's row: still replaying
    expect(status.textContent).toBe("Replaying trial 5 step 2");
    expect(section.dataset.replaying).toBe("1");
    replaying = null; // the replay ended, or Back to live: the worker cleared its row
    await v.poll();
    expect(status.textContent).toBe("Worker a (running job 3)");
    expect(section.dataset.replaying).toBe("");
    refuse = true;
    await v.replay(5, null);
    expect(bodies[1]).toEqual(["/api/workers/a/replay", { trial_id: 5, step_index: null }]);
    expect(status.textContent).toBe("worker a is busy");
    expect(status.classList.contains("error")).toBe(true);
    v.stop();
  });

  it("asks for the viewer only once its token is here, even when a job is chosen first", async () => {
    const calls: string[] = [];
    let setCookie: (() => void) | null = null;
    vi.stubGlobal("fetch", async (url: string, init?: RequestInit) => {
      calls.push(`${init?.method ?? "GET"} ${url}`);
      if (url === "/api/viewer/session") {
        await new Promise<void>((r) => (setCookie = r)); // a slow answer
        calls.push("token here");
        return token("tok1");
      }
      return json({ data: [w("a", 3)], count: 1 });
    });
    const section = document.createElement("section");
    const v = new Viewer(section);
    const started = v.start();
    v.setJob(3); // the dashboard selects a job while the session is on its way
    await new Promise((r) => setTimeout(r, 20));
    expect(section.querySelector("iframe")).toBeNull();
    setCookie!();
    await started;
    await v.poll();
    v.stop();
    expect(section.querySelector("iframe#viewer")!.getAttribute("src")).toBe("/viewer/a/t/tok1/");
    expect(calls.indexOf("token here")).toBeLessThan(calls.lastIndexOf("GET /api/workers"));
  });

  it("renews the token at half its life and reloads the frame with a fresh one only when the API was away past its expiry", async () => {
    vi.useFakeTimers({ toFake: ["setTimeout", "clearTimeout", "setInterval", "clearInterval", "Date"] });
    let issued = 0;
    let down = false;
    let workers = [w("a", 3)];
    vi.stubGlobal("fetch", async (url: string) => {
      if (url === "/api/viewer/session") return token(`tok${++issued}`, 60);
      if (down) throw new TypeError("Failed to fetch");
      return json({ data: workers, count: workers.length });
    });
    const section = document.createElement("section");
    const v = new Viewer(section);
    await v.start();
    const src = () => section.querySelector("iframe#viewer")?.getAttribute("src");
    expect(src()).toBe("/viewer/a/t/tok1/");
    await vi.advanceTimersByTimeAsync(30_000); // half of 60 s: a fresh token, the frame kept
    expect(issued).toBe(2);
    expect(src()).toBe("/viewer/a/t/tok1/");
    workers = [w("b", 3)];
    await v.poll(); // a new frame takes the newest token
    expect(src()).toBe("/viewer/b/t/tok2/");
    const frame = section.querySelector("iframe#viewer");
    down = true; // the API restarts while the token is good: viser reconnects with it
    await v.poll();
    down = false;
    await v.poll();
    await vi.advanceTimersByTimeAsync(65_000); // tok2 (given at 30 s, for 60 s) expired, the socket stayed up
    expect(section.querySelector("iframe#viewer")).toBe(frame);
    down = true; // away now, past tok2's expiry: the dropped socket cannot reconnect
    await v.poll();
    expect(section.querySelector("iframe#viewer")).toBe(frame);
    down = false;
    await v.poll();
    expect(section.querySelector("iframe#viewer")).not.toBe(frame);
    expect(src()).toBe(`/viewer/b/t/tok${issued}/`);
    expect(issued).toBeGreaterThan(2);
    v.stop();
  });
});
