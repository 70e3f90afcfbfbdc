// The two-point choice: snapping clicks to candidates and the order left → right.
import type { Candidate, Side } from "./types";

export interface Selection {
  left: Candidate | null;
  right: Candidate | null;
  last: Side | null; // the side set most recently, removed first
  /** the pair is a policy's suggestion, untouched: nothing of it was clicked yet */
  suggested?: boolean;
}

export const empty: Selection = { left: null, right: null, last: null };

/** A suggested pair as the selection it starts with: both points, none of them the user's. */
export function suggested(left: Candidate, right: Candidate): Selection {
  return { left, right, last: null, suggested: true };
}

/**
 * What Backspace does to a selection: remove the point set last, or (with no points of the
 * user's own on screen: none at all, or a suggestion left as it came) undo the last
 * submission. A suggestion is the policy's, not a point the user set, so Backspace does not
 * take it apart point by point.
 */
export function backspace(sel: Selection): "remove" | "undo" {
  return isEmpty(sel) || sel.suggested ? "undo" : "remove";
}

export function nearest(
  candidates: readonly Candidate[],
  x: number,
  y: number,
  side?: Side,
): Candidate | null {
  let best: Candidate | null = null;
  let bestD = Infinity;
  for (const c of candidates) {
    if (side && c.side !== side) continue;
    const d = (c.x - x) ** 2 + (c.y - y) ** 2;
    if (d < bestD) {
      bestD = d;
      best = c;
    }
  }
  return best;
}

function set(sel: Selection, c: Candidate): Selection {
  const { suggested: _s, ...own } = sel; // a point set by the user: the pair is theirs now
  return c.side === "left" ? { ...own, left: c, last: "left" } : { ...own, right: c, last: "right" };
}

/** First click picks the left point, the second the right; later clicks move the nearer side. */
export function click(
  sel: Selection,
  candidates: readonly Candidate[],
  x: number,
  y: number,
): Selection {
  const side: Side | undefined = !sel.left ? "left" : !sel.right ? "right" : undefined;
  const c = nearest(candidates, x, y, side);
  return c ? set(sel, c) : sel;
}

/** Pick a given candidate (keyboard): it fills its own side. */
export function pick(sel: Selection, c: Candidate): Selection {
  return set(sel, c);
}

export function removeLast(sel: Selection): Selection {
  if (sel.last === "right" || (sel.last === null && sel.right)) {
    return { ...sel, right: null, last: sel.left ? "left" : null };
  }
  if (sel.left) return { ...sel, left: null, last: sel.right ? "right" : null };
  return sel;
}

export function isEmpty(sel: Selection): boolean {
  return !sel.left && !sel.right;
}

export function isComplete(sel: Selection): boolean {
  return !!sel.left && !!sel.right;
}

/** The candidate nearest to `from` in direction (dx, dy), for arrow-key navigation. */
export function step(
  candidates: readonly Candidate[],
  from: Candidate,
  dx: number,
  dy: number,
): Candidate {
  let best = from;
  let bestCost = Infinity;
  for (const c of candidates) {
    const along = (c.x - from.x) * dx + (c.y - from.y) * dy;
    if (along <= 0) continue;
    const across = Math.abs((c.x - from.x) * dy - (c.y - from.y) * dx);
    const cost = along + 2 * across;
    if (cost < bestCost) {
      bestCost = cost;
      best = c;
    }
  }
  return best;
}
