// The 3D viewer panel: an iframe on a worker's viewer, chosen by the selected job.
//
// viser's page runs scripts the dashboard cannot vet, so the iframe is sandboxed (scripts, no
// same origin): the page gets an opaque origin and cannot read this page's localStorage (the
// key) or call the API. It cannot send the key either, so its URL carries a short-lived viewer
// token (docs/viewer-access.md), which viser keeps in its websocket's URL.
import { ApiError, getJson, postJson } from "./api";
import { errorMessage } from "./html";
import type { ListOf, ReplayResponse, ViewerSession, WorkerPublic } from "./types";

export const NO_VIEWER = "No worker with a 3D viewer is running";
const POLL_MS = 5000;
const REPLAY_POLL_MS = 1000; // while a replay plays: its end shows within a second
/** what the viewer's iframe may do: run scripts, in an opaque origin (no allow-same-origin) */
export const VIEWER_SANDBOX = "allow-scripts";

/** The URL of a worker's viewer page with a viewer token in its path. */
export function viewerSrc(viewerPath: string, token: string): string {
  const base = viewerPath.endsWith("/") ? viewerPath : `${viewerPath}/`;
  return `${base}t/${encodeURIComponent(token)}/`;
}

function usable(w: WorkerPublic): boolean {
  return w.alive && !!w.viewer_path;
}

/**
 * The worker to show: the one running the selected job, else the one already shown while it
 * stays usable (the iframe does not reload), else the first alive worker with a viewer.
 */
export function chooseWorker(
  workers: WorkerPublic[],
  selectedJobId: number | null,
  currentId: string | null = null,
): WorkerPublic | null {
  const ok = workers.filter(usable);
  return (
    (selectedJobId !== null ? ok.find((w) => w.job_id === selectedJobId) : undefined) ??
    ok.find((w) => w.id === currentId) ??
    ok[0] ??
    null
  );
}

/** A worker and what it does; a job the jobs table does not list (an executed label, queued
 * by flatcell itself) is named by what it does, not by an id the supervisor cannot find. */
export function workerLabel(w: WorkerPublic | null): string {
  if (!w) return NO_VIEWER;
  if (w.job_id === null) return `Worker ${w.id} (idle)`;
  return w.job_internal ? `Worker ${w.id} (executing a demonstrator's label)` : `Worker ${w.id} (running job ${w.job_id})`;
}

export function replayLabel(trialId: number, stepIndex: number | null): string {
  return stepIndex === null ? `Replaying trial ${trialId}` : `Replaying trial ${trialId} step ${stepIndex}`;
}

/** The status line for a worker: what its viewer replays now (its row says), else its job. */
export function viewerLine(w: WorkerPublic | null): string {
  if (w && w.replay_trial_id !== null && w.replay_trial_id !== undefined) {
    return replayLabel(w.replay_trial_id, w.replay_step_index ?? null);
  }
  return workerLabel(w);
}

export class Viewer {
  private worker: WorkerPublic | null = null;
  private jobId: number | null = null;
  private timer = 0;
  private frame: HTMLIFrameElement | null = null;
  private readonly status: HTMLElement;
  private readonly holder: HTMLElement;
  /** an error stays until the worker shown changes */
  private note: { text: string; error: boolean } | null = null;
  private inflight: Promise<void> | null = null;
  private again = false;
  /** the viewer token: no iframe is made before one is here (else a 401, blank) */
  private session: Promise<void> | null = null;
  private token: { value: string; expiresAt: number } | null = null;
  /** the shown iframe's token's expiry, and whether the API was unreachable since it loaded */
  private frameExpires = 0;
  private lostSince = false;
  private renewTimer = 0;
  private fast = 0;
  private stopped = false;

  constructor(private readonly section: HTMLElement) {
    section.innerHTML = `
      <h2>3D viewer</h2>
      <p id="viewer-status" role="status">Looking for workers…</p>
      <div class="viewer-frame"></div>`;
    this.status = section.querySelector("#viewer-status")!;
    this.holder = section.querySelector(".viewer-frame")!;
  }

  async start(): Promise<void> {
    this.session = this.renew();
    await this.poll();
    this.timer = window.setInterval(() => void this.poll(), POLL_MS);
  }

  stop(): void {
    this.stopped = true;
    window.clearInterval(this.timer);
    window.clearTimeout(this.fast);
    window.clearTimeout(this.renewTimer);
  }

  /**
   * Fetch a fresh viewer token, and the next one at half its life. A new iframe takes the
   * newest; one already open keeps its websocket past its token's expiry (the API re-checks
   * the key itself), but needs a fresh token to connect again.
   */
  private async renew(): Promise<void> {
    try {
      const s = await postJson<ViewerSession>("/api/viewer/session");
      this.token = { value: s.token, expiresAt: Date.now() + s.expires_in_s * 1000 };
      if (!this.stopped) this.renewTimer = window.setTimeout(() => void this.renew(), (s.expires_in_s * 1000) / 2);
    } catch (e) {
      this.note = { text: `Viewer session: ${errorMessage(e)}`, error: true };
      this.say(this.note.text, true);
      if (!this.stopped) this.renewTimer = window.setTimeout(() => void this.renew(), POLL_MS);
    }
  }

  setJob(jobId: number | null): void {
    if (jobId === this.jobId) return;
    this.jobId = jobId;
    void this.poll();
  }

  /** Fetch the workers and show the chosen one; a call during a fetch makes one more after it. */
  poll(): Promise<void> {
    if (this.inflight) {
      this.again = true;
      return this.inflight;
    }
    this.inflight = (async () => {
      do {
        this.again = false;
        try {
          const res = await getJson<ListOf<WorkerPublic>>("/api/workers");
          if (this.session) await this.session; // the iframe may ask for the viewer only now
          this.show(chooseWorker(res.data, this.jobId, this.worker?.id ?? null));
        } catch (e) {
          this.lostSince = true; // the API was away: the viewer's websocket may have dropped
          this.say(`Workers: ${errorMessage(e)}`, true);
        }
      } while (this.again);
    })().finally(() => {
      this.inflight = null;
    });
    return this.inflight;
  }

  private show(w: WorkerPublic | null): void {
    const changed = w?.id !== this.worker?.id || w?.job_id !== this.worker?.job_id;
    if (changed) this.note = null;
    this.worker = w;
    // A dropped websocket reconnects with its page's token: once that has expired, only a
    // fresh page (a fresh token) gets back in.
    const stale = this.lostSince && Date.now() >= this.frameExpires;
    if (!w || !this.token) {
      this.frame?.remove();
      this.frame = null;
    } else if (!this.frame || this.frame.dataset.workerId !== w.id || this.frame.dataset.viewerPath !== w.viewer_path || stale) {
      this.frame?.remove();
      this.frame = document.createElement("iframe");
      this.frame.id = "viewer";
      this.frame.title = "3D viewer";
      this.frame.setAttribute("sandbox", VIEWER_SANDBOX);
      this.frame.dataset.workerId = w.id;
      this.frame.dataset.viewerPath = w.viewer_path!;
      this.frame.src = viewerSrc(w.viewer_path!, this.token.value);
      this.frameExpires = this.token.expiresAt;
      this.lostSince = false;
      this.holder.append(this.frame);
    } else if (this.lostSince && this.frameExpires - Date.now() > 2 * POLL_MS) {
      this.lostSince = false; // back while the token was good: viser reconnected with it
    }
    this.section.dataset.workerId = w?.id ?? "";
    const replaying = !!w && w.replay_trial_id !== null && w.replay_trial_id !== undefined;
    this.section.dataset.replaying = replaying ? "1" : "";
    if (this.note) this.say(this.note.text, this.note.error);
    else this.say(viewerLine(w));
    window.clearTimeout(this.fast);
    if (replaying && !this.stopped) this.fast = window.setTimeout(() => void this.poll(), REPLAY_POLL_MS);
  }

  private say(text: string, error = false): void {
    this.status.textContent = text;
    this.status.classList.toggle("error", error);
  }

  /** Ask the shown worker to replay a trial (stepIndex null) or one of its operations. */
  async replay(trialId: number, stepIndex: number | null): Promise<void> {
    if (!this.worker) await this.poll();
    const w = this.worker;
    if (!w) {
      this.note = { text: NO_VIEWER, error: true };
      this.say(NO_VIEWER, true);
      return;
    }
    try {
      const res = await postJson<ReplayResponse>(`/api/workers/${encodeURIComponent(w.id)}/replay`, {
        trial_id: trialId,
        step_index: stepIndex,
      });
      // The worker's row says so from now until the replay ends (or Back to live).
      this.note = null;
      this.say(replayLabel(res.trial_id ?? trialId, res.step_index ?? stepIndex));
      this.section.scrollIntoView?.({ behavior: "smooth", block: "nearest" });
      void this.poll();
    } catch (e) {
      this.note = { text: e instanceof ApiError ? e.message : errorMessage(e), error: true };
      this.say(this.note.text, this.note.error);
    }
  }
}
