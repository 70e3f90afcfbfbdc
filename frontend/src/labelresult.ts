// The executed result of the last label (annotate page): what the pull did on the simulated
// cell from the image's start. Polled, never awaited by the labelling loop.

import { coveragePct } from "./html";
import type { ExecutionPublic, Suggestion } from "./types";

export type { Suggestion };
// The API's schema says only `string` (its description lists these): the page narrows it.
export type ExecutionStatus = "queued" | "running" | "done" | "failed" | "cancelled";

export type Execution = Omit<ExecutionPublic, "status"> & { status: ExecutionStatus };

export const POLL_MS = 400; // first polls: the result usually lands in 2–5 s
export const GIVE_UP_MS = 120_000;

export function isFinal(status: ExecutionStatus): boolean {
  return status === "done" || status === "failed" || status === "cancelled";
}

/** Poll every 400 ms for the first 10 s, then every 2 s. */
export function pollDelay(elapsedMs: number): number {
  return elapsedMs < 10_000 ? POLL_MS : 2000;
}

const pc = (v: number | null) => coveragePct(v, 0); // never above 100%

/** One line: "coverage 64% → 91% · reward +0.75", or where it stands. */
export function resultLine(e: Execution): string {
  if (e.status === "queued") return `image ${e.image_id}: waiting for the cell…`;
  if (e.status === "running") return `image ${e.image_id}: the arms are pulling…`;
  if (e.status === "cancelled") return `image ${e.image_id}: not executed (the label was undone)`;
  if (e.status === "failed") return `image ${e.image_id}: not executed (${e.error ?? "failed"})`;
  if (e.coverage_after === null) {
    return `image ${e.image_id}: the pull could not be made (${e.stop_reason ?? "?"})`;
  }
  const r = e.reward === null ? "–" : `${e.reward >= 0 ? "+" : ""}${e.reward.toFixed(2)}`;
  return `image ${e.image_id}: coverage ${pc(e.coverage_before)} → ${pc(e.coverage_after)} · reward ${r}`;
}

/** The result panel's title: "executed" only once it was (before that, where it stands). */
export function resultHeading(status: ExecutionStatus): string {
  if (status === "queued") return "Your last label: waiting for the cell";
  if (status === "running") return "Your last label: on the cell now";
  if (status === "done") return "Your last label, executed";
  return "Your last label: not executed";
}

/** The reward's tone for styling: good (≥ 0.5), some (> 0), bad. */
export function rewardTone(e: Execution): "good" | "some" | "bad" | "" {
  if (e.status !== "done" || e.reward === null) return "";
  return e.reward >= 0.5 ? "good" : e.reward > 0 ? "some" : "bad";
}

/** What a suggestion's outcome will be if submitted as is (shown before Enter). */
export function suggestionState(s: Suggestion | null, leftId: number | null, rightId: number | null): string {
  if (!s) return "";
  const same = (leftId === s.left_candidate_id ? 1 : 0) + (rightId === s.right_candidate_id ? 1 : 0);
  if (same === 2) return `Suggested by ${s.policy}: Enter accepts it; a click replaces the nearer point.`;
  return `Suggestion by ${s.policy} changed (${same} of 2 points kept): Enter submits your pair.`;
}
