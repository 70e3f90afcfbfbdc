import { describe, expect, it } from "vitest";
import { stepMarks } from "./stepdraw";

describe("stepMarks", () => {
  it("puts the points at action_px on a 256-px canvas", () => {
    expect(stepMarks([40, 120.5, 200, 118])).toEqual({ left: { x: 40, y: 120.5 }, right: { x: 200, y: 118 } });
  });

  it("scales to a canvas of another size", () => {
    expect(stepMarks([40, 120, 200, 118], 512)).toEqual({ left: { x: 80, y: 240 }, right: { x: 400, y: 236 } });
    expect(stepMarks([40, 120, 200, 118], 128)?.right).toEqual({ x: 100, y: 59 });
  });

  it("draws nothing for a malformed action", () => {
    expect(stepMarks([1, 2, 3])).toBeNull();
    expect(stepMarks([1, 2, 3, null])).toBeNull();
    expect(stepMarks([1, 2, NaN, 4])).toBeNull();
    expect(stepMarks(null)).toBeNull();
  });
});
