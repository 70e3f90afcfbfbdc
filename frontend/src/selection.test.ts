import { describe, expect, it } from "vitest";
import * as sel from "./selection";
import type { Candidate } from "./types";

const grid: Candidate[] = [
  { id: 1, x: 10, y: 10, side: "left" },
  { id: 2, x: 10, y: 30, side: "left" },
  { id: 3, x: 50, y: 10, side: "right" },
  { id: 4, x: 50, y: 30, side: "right" },
];

describe("snapping", () => {
  it("snaps to the nearest candidate of the asked side", () => {
    expect(sel.nearest(grid, 12, 28)?.id).toBe(2);
    expect(sel.nearest(grid, 12, 28, "right")?.id).toBe(4);
    expect(sel.nearest([], 0, 0)).toBeNull();
  });

  it("takes the left point first, then the right, even if the click is on the other half", () => {
    let s = sel.click(sel.empty, grid, 49, 9); // a click near a right candidate
    expect(s.left?.id).toBe(1);
    expect(s.right).toBeNull();
    s = sel.click(s, grid, 11, 31); // a click near a left candidate
    expect(s.right?.id).toBe(4);
    expect(sel.isComplete(s)).toBe(true);
  });

  it("moves the nearer side once both are set", () => {
    let s = sel.click(sel.click(sel.empty, grid, 10, 10), grid, 50, 10);
    s = sel.click(s, grid, 11, 29);
    expect(s.left?.id).toBe(2);
    expect(s.right?.id).toBe(3);
    expect(s.last).toBe("left");
  });

  it("removes the point set last, then the other", () => {
    let s = sel.click(sel.click(sel.empty, grid, 10, 10), grid, 50, 10);
    s = sel.removeLast(s);
    expect(s.right).toBeNull();
    expect(s.left?.id).toBe(1);
    s = sel.removeLast(s);
    expect(sel.isEmpty(s)).toBe(true);
    expect(sel.removeLast(s)).toEqual(s);
  });

  it("steps the keyboard cursor to the neighbour in the arrow's direction", () => {
    expect(sel.step(grid, grid[0], 1, 0).id).toBe(3);
    expect(sel.step(grid, grid[0], 0, 1).id).toBe(2);
    expect(sel.step(grid, grid[0], -1, 0).id).toBe(1); // nothing further left: stays
  });

  it("leaves a suggestion whole to Backspace (undo), until the user sets a point of their own", () => {
    const s = sel.suggested(grid[0], grid[3]);
    expect(sel.isComplete(s)).toBe(true);
    expect(sel.backspace(s)).toBe("undo"); // one press undoes the last submission
    expect(sel.backspace(sel.empty)).toBe("undo");
    const moved = sel.click(s, grid, 11, 29); // replaces the nearer point: the pair is the user's
    expect(moved.left?.id).toBe(2);
    expect(moved.suggested).toBeUndefined();
    expect(sel.backspace(moved)).toBe("remove");
    expect(sel.removeLast(moved).left).toBeNull(); // the point just set goes first
    expect(sel.backspace(sel.pick(s, grid[2]))).toBe("remove"); // a keyboard pick too
  });
});
