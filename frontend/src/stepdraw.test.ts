import { describe, expect, it } from "vitest";
import { ApiError } from "./api";
import { stepMarks, transient } from "./stepdraw";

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

describe("transient", () => {
  it("tries again after a network error, a busy server or a decode failure", () => {
    expect(transient(new TypeError("Failed to fetch"))).toBe(true);
    expect(transient(new ApiError(500, "boom"))).toBe(true);
    expect(transient(new ApiError(429, "slow down"))).toBe(true);
    expect(transient(new DOMException("The source image cannot be decoded.", "EncodingError"))).toBe(true);
  });

  it("does not try again when the answer will not change", () => {
    expect(transient(new ApiError(404, "step 3 failed and has no after image"))).toBe(false);
    expect(transient(new ApiError(401, "log in"))).toBe(false);
  });
});
