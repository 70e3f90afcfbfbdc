import { describe, expect, it } from "vitest";
import { afterVerdict, columns, moveTo, reviewAction } from "./reviewkeys";

describe("review keys", () => {
  it("maps A and R to verdicts, N to the note, others to nothing", () => {
    expect(reviewAction("a", 4)).toEqual({ type: "verdict", verdict: "accepted" });
    expect(reviewAction("R", 4)).toEqual({ type: "verdict", verdict: "rejected" });
    expect(reviewAction("n", 4)).toEqual({ type: "note" });
    expect(reviewAction("x", 4)).toBeNull();
    expect(reviewAction("Enter", 4)).toBeNull();
  });

  it("moves by one sideways and by a row up and down", () => {
    expect(reviewAction("ArrowRight", 4)).toEqual({ type: "move", delta: 1 });
    expect(reviewAction("ArrowLeft", 4)).toEqual({ type: "move", delta: -1 });
    expect(reviewAction("ArrowDown", 4)).toEqual({ type: "move", delta: 4 });
    expect(reviewAction("ArrowUp", 3)).toEqual({ type: "move", delta: -3 });
    expect(reviewAction("ArrowDown", 0)).toEqual({ type: "move", delta: 1 });
  });

  it("stops at the grid's ends", () => {
    expect(moveTo(0, -1, 5)).toBe(0);
    expect(moveTo(3, 4, 5)).toBe(4);
    expect(moveTo(1, 1, 5)).toBe(2);
    expect(moveTo(0, 1, 0)).toBe(-1);
    expect(afterVerdict(4, 5)).toBe(4);
    expect(afterVerdict(1, 5)).toBe(2);
  });

  it("counts a row's cards from their top edges", () => {
    expect(columns([10, 10, 10, 220, 220])).toBe(3);
    expect(columns([10, 10])).toBe(2);
    expect(columns([])).toBe(1);
  });
});
