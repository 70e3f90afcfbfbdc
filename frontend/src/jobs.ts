// The jobs table's state, kept pure: a list snapshot and live `job` events merged by id.
import type { JobPublic } from "./types";

interface Entry {
  job: JobPublic;
  seq: number; // the event count when this version arrived
}

/**
 * Jobs by id. Live events always win; a snapshot (GET /api/jobs) fetched while events kept
 * coming does not overwrite a job that an event updated after the snapshot was asked for.
 */
export class JobStore {
  private byId = new Map<number, Entry>();
  private seq = 0;

  /** Call before asking for a snapshot; pass the token to applySnapshot. */
  beginSnapshot(): number {
    return this.seq;
  }

  applySnapshot(jobs: JobPublic[], token: number): void {
    for (const job of jobs) {
      const old = this.byId.get(job.id);
      if (old && old.seq > token) continue; // an event newer than the snapshot
      this.byId.set(job.id, { job, seq: token });
    }
  }

  /**
   * Upsert one job from a live event; true when the row must be redrawn. A shard's event is
   * left out: it is part of its job, whose own row counts its progress (and holds its trials).
   */
  applyEvent(job: JobPublic): boolean {
    if (job.parent_id !== null && job.parent_id !== undefined) return false;
    this.seq++;
    const old = this.byId.get(job.id);
    this.byId.set(job.id, { job, seq: this.seq });
    return !old || JSON.stringify(old.job) !== JSON.stringify(job);
  }

  get(id: number): JobPublic | undefined {
    return this.byId.get(id)?.job;
  }

  /** Newest first (ids grow with creation). */
  list(limit = Infinity): JobPublic[] {
    return [...this.byId.values()]
      .map((e) => e.job)
      .sort((a, b) => b.id - a.id)
      .slice(0, limit);
  }
}

export interface Selection {
  id: number;
  /** true once the supervisor clicked a row: automatic following stops */
  manual: boolean;
}

/**
 * Which job the dashboard shows. A clicked row stays. Otherwise the newest running job,
 * else the job already shown, else `withTrials` (the newest job that has trials, from
 * GET /api/jobs?has_trials=true: a page opened after a generate or train job shows trials,
 * not "no trials"), else the newest job.
 */
export function pickJob(jobs: JobPublic[], current: Selection | null, withTrials: number | null = null): Selection | null {
  if (current?.manual) return current;
  const newest = [...jobs].sort((a, b) => b.id - a.id);
  const running = newest.find((j) => j.status === "running");
  if (running) return { id: running.id, manual: false };
  if (current && jobs.some((j) => j.id === current.id)) return current;
  if (withTrials !== null && jobs.some((j) => j.id === withTrials)) return { id: withTrials, manual: false };
  return newest.length ? { id: newest[0].id, manual: false } : null;
}

export function isActive(job: Pick<JobPublic, "status">): boolean {
  return job.status === "queued" || job.status === "running";
}

/** The progress cell's text, exactly "DONE/TOTAL". */
export function progressText(job: Pick<JobPublic, "progress_done" | "progress_total">): string {
  return `${job.progress_done}/${job.progress_total}`;
}

function list(v: unknown): string | null {
  if (Array.isArray(v) && v.length) return v.map(String).join(", ");
  if (typeof v === "string" && v) return v;
  if (typeof v === "number") return String(v);
  return null;
}

/** A short line from the params: policies, fabrics, tier (and the cut piece unless it is the
 * square) and the size of the job. */
export function jobSummary(job: Pick<JobPublic, "kind" | "params">): string {
  const p = job.params ?? {};
  const parts: string[] = [];
  if (job.kind === "train") {
    parts.push(`learned/${list(p.name) ?? "pa"}`);
    const sources = list(p.sources);
    if (sources) parts.push(sources);
    if (p.pn_epochs !== undefined) parts.push(`PN ${p.pn_epochs} + AN ${p.an_epochs} epochs`);
    return parts.join(" · ");
  }
  for (const v of [p.policy ?? p.policies, p.fabric ?? p.fabrics, p.tier]) {
    const s = list(v);
    if (s) parts.push(s);
  }
  if (typeof p.shape === "string" && p.shape && p.shape !== "square") parts.push(p.shape);
  if (typeof p.trials === "number") parts.push(`${p.trials} trials`);
  if (typeof p.count === "number") parts.push(`${p.count} images`);
  if (typeof p.seeds === "number") parts.push(`${p.seeds} seeds`);
  else if (typeof p.seed_list === "string") parts.push(`seeds ${p.seed_list}`);
  return parts.join(" · ");
}
