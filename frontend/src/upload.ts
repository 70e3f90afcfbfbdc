// Camera images in: each dropped file goes to POST /api/images on its own, so that every file
// gets its own result (added, already there, refused with the server's reason).
import { ApiError } from "./api";
import type { ListOf, UploadedImage } from "./types";

export type Outcome = "added" | "duplicate" | "refused";

export interface FileResult {
  name: string;
  outcome: Outcome;
  /** the image's id when it is in the queue */
  imageId: number | null;
  /** the reason a file was refused */
  detail: string;
}

/** A file's line: "added as image 12", "already there (image 7)", "refused: …". */
export function resultText(r: FileResult): string {
  if (r.outcome === "added") return `added as image ${r.imageId}`;
  if (r.outcome === "duplicate") return `already there (image ${r.imageId})`;
  return `refused: ${r.detail}`;
}

/**
 * The server's reason without the file's name in front: each file is sent alone and its line
 * already starts with its name, so "notes.txt: not an image" reads as "not an image".
 */
export function withoutName(name: string, detail: string): string {
  for (const lead of [`${name}: `, `'${name}': `, `"${name}": `]) {
    if (detail.startsWith(lead)) return detail.slice(lead.length);
  }
  return detail;
}

/** A file's result from the server's answer to its upload (or the error it raised). */
export function resultOf(name: string, answer: ListOf<UploadedImage> | unknown): FileResult {
  if (answer instanceof Error) {
    const detail = answer instanceof ApiError ? withoutName(name, answer.message) : `not sent: ${answer.message}`;
    return { name, outcome: "refused", imageId: null, detail };
  }
  const img = (answer as ListOf<UploadedImage>).data?.[0];
  if (!img) return { name, outcome: "refused", imageId: null, detail: "the server took no image" };
  return { name, outcome: img.created ? "added" : "duplicate", imageId: img.id, detail: "" };
}

/** Counts per outcome, for the summary line. */
export function tally(results: FileResult[]): Record<Outcome, number> {
  const out: Record<Outcome, number> = { added: 0, duplicate: 0, refused: 0 };
  for (const r of results) out[r.outcome]++;
  return out;
}

/**
 * Run `work` on every item, at most `limit` at a time, in order of start; `onDone` as each
 * ends. Resolves with the results in the items' order.
 */
export async function pool<T, R>(items: T[], limit: number, work: (item: T) => Promise<R>, onDone?: (r: R, i: number) => void): Promise<R[]> {
  const out: R[] = new Array(items.length);
  let next = 0;
  const lane = async () => {
    while (next < items.length) {
      const i = next++;
      out[i] = await work(items[i]);
      onDone?.(out[i], i);
    }
  };
  await Promise.all(Array.from({ length: Math.min(limit, items.length) }, lane));
  return out;
}
