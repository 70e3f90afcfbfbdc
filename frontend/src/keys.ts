// Keyboard map of the annotate page, kept pure so it can be unit-tested.

export type Action =
  | { type: "submit" }
  | { type: "back" } // remove the last point, or undo the last submission
  | { type: "skip" } // open the skip-reason choice
  | { type: "outline" } // show or hide the fabric mask's outline
  | { type: "reason"; index: number }
  | { type: "cancel" }
  | { type: "move"; dx: number; dy: number }
  | { type: "pick" };

export type Mode = "label" | "skip";

export const SKIP_REASONS = ["folded over", "image unclear", "already flat", "other"];

const MOVES: Record<string, [number, number]> = {
  ArrowLeft: [-1, 0],
  ArrowRight: [1, 0],
  ArrowUp: [0, -1],
  ArrowDown: [0, 1],
};

export function actionFor(key: string, mode: Mode): Action | null {
  if (mode === "skip") {
    const n = Number.parseInt(key, 10);
    if (n >= 1 && n <= SKIP_REASONS.length) return { type: "reason", index: n - 1 };
    if (key === "Escape" || key === "s" || key === "S") return { type: "cancel" };
    return null;
  }
  if (key === "Enter") return { type: "submit" };
  if (key === "Backspace") return { type: "back" };
  if (key === "s" || key === "S") return { type: "skip" };
  if (key === "o" || key === "O") return { type: "outline" };
  if (key === " " || key === "Spacebar") return { type: "pick" };
  const m = MOVES[key];
  if (m) return { type: "move", dx: m[0], dy: m[1] };
  return null;
}
