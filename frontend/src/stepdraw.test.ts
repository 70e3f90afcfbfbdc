// @vitest-environment jsdom
import { describe, expect, it } from "vitest";
import { ApiError } from "./api";
import { css, stepMarks, transient } from "./stepdraw";
import { stepHtml } from "./trialview";
import type { StepPublic } from "./types";

describe("stepMarks", () => {
  it("puts the points at action_px on a canvas the image's size", () => {
    expect(stepMarks([40, 120.5, 200, 118], 256)).toEqual({ left: { x: 40, y: 120.5 }, right: { x: 200, y: 118 } });
  });

  it("scales to a canvas of another size, and from an image of another size", () => {
    expect(stepMarks([40, 120, 200, 118], 256, 512)).toEqual({ left: { x: 80, y: 240 }, right: { x: 400, y: 236 } });
    expect(stepMarks([40, 120, 200, 118], 256, 128)?.right).toEqual({ x: 100, y: 59 });
    expect(stepMarks([40, 120, 100, 118], 128, 256)?.right).toEqual({ x: 200, y: 236 });
  });

  it("draws nothing for a malformed action", () => {
    expect(stepMarks([1, 2, 3], 256)).toBeNull();
    expect(stepMarks([1, 2, 3, null], 256)).toBeNull();
    expect(stepMarks([1, 2, NaN, 4], 256)).toBeNull();
    expect(stepMarks(null, 256)).toBeNull();
  });
});

describe("css", () => {
  it("writes the server's colours for a canvas", () => {
    expect(css({ r: 0, g: 200, b: 0 })).toBe("rgb(0,200,0)");
    expect(css({ r: 255, g: 212, b: 0 }, 0.9)).toBe("rgba(255,212,0,0.9)");
  });
});

describe("stepHtml", () => {
  it("makes the step's canvases the size of the server's images", () => {
    const s: StepPublic = {
      id: 3, index: 0, status: "ok", coverage_before: 0.5, coverage_after: 0.6, action_px: [1, 2, 3, 4],
      action_table_m: null, noise_px: null, reward: 0.1, peak_force_n: 3, travel_m: 0.1, stop_reason: "force",
      error: null, timings_s: null, before_url: "/api/steps/3/before.png", after_url: "/api/steps/3/after.png",
      replay: false,
    };
    const box = document.createElement("div");
    box.innerHTML = stepHtml(s, 320);
    const canvases = [...box.querySelectorAll("canvas")];
    expect(canvases.map((c) => [c.className, c.width, c.height])).toEqual([["before", 320, 320], ["after", 320, 320]]);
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
