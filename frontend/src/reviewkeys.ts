// The review page's keyboard, kept pure: A accepts, R rejects, arrows move through the grid,
// N goes to the note.

export type ReviewAction =
  | { type: "verdict"; verdict: "accepted" | "rejected" }
  | { type: "move"; delta: number }
  | { type: "note" };

/** The action of a key on a grid `cols` cards wide; null for other keys. */
export function reviewAction(key: string, cols: number): ReviewAction | null {
  switch (key) {
    case "a":
    case "A":
      return { type: "verdict", verdict: "accepted" };
    case "r":
    case "R":
      return { type: "verdict", verdict: "rejected" };
    case "n":
    case "N":
      return { type: "note" };
    case "ArrowLeft":
      return { type: "move", delta: -1 };
    case "ArrowRight":
      return { type: "move", delta: 1 };
    case "ArrowUp":
      return { type: "move", delta: -Math.max(1, cols) };
    case "ArrowDown":
      return { type: "move", delta: Math.max(1, cols) };
    default:
      return null;
  }
}

/** The card a move lands on: within the grid, a move past an end stops at it. */
export function moveTo(index: number, delta: number, count: number): number {
  if (count <= 0) return -1;
  return Math.min(count - 1, Math.max(0, index + delta));
}

/** After a verdict: the next card, or the last one when this was the last. */
export function afterVerdict(index: number, count: number): number {
  return moveTo(index, 1, count);
}

/** How many cards a row of the grid holds, from the cards' top edges. */
export function columns(tops: number[]): number {
  if (!tops.length) return 1;
  const n = tops.findIndex((t) => Math.abs(t - tops[0]) > 1);
  return n === -1 ? tops.length : n;
}
