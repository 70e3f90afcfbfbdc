// @vitest-environment jsdom
import { afterEach, describe, expect, it } from "vitest";
import { applyOutlineShown, outlineCount, outlinePath, outlineShown, outlineSvg, refusalText, refusalTitle, setOutlineShown } from "./outline";
import { stepHtml } from "./trialview";
import type { StepPublic } from "./types";

const square = [[[10, 10], [20, 10], [20, 20], [10, 20]]];

function stepOf(): StepPublic {
  return {
    id: 1, index: 0, status: "ok", coverage_before: 0.6, coverage_after: 0.7, action_px: [1, 2, 3, 4],
    action_table_m: null, noise_px: null, reward: 0.2, peak_force_n: 2, travel_m: 0.1, stop_reason: "force",
    error: null, timings_s: null, before_url: "/b.png", after_url: "/a.png", replay: false,
  };
}

describe("the mask outline", () => {
  afterEach(() => localStorage.clear());

  it("is one SVG path over the image, at pixel centres, a sub-path per polygon", () => {
    expect(outlinePath(square)).toBe("M10.5 10.5L20.5 10.5L20.5 20.5L10.5 20.5Z");
    expect(outlineCount([...square, [[0, 0], [5, 5], [0, 5]]])).toBe(2);
  });

  it("draws nothing for no outline, and keeps anything but numbers out of the markup", () => {
    expect(outlinePath(null)).toBe("");
    expect(outlinePath([])).toBe("");
    expect(outlinePath([[[1, 1]]])).toBe(""); // one point is no line
    expect(outlinePath([[[1, 1], ["<script>", 2], [3, 3]]])).toBe("M1.5 1.5L3.5 3.5Z");
    expect(outlineSvg(null, 256, 256)).toBe("");
  });

  it("lies over the image in its pixels and can be hidden, remembered for the next page", () => {
    const host = document.createElement("div");
    host.innerHTML = outlineSvg(square, 256, 256);
    const svg = host.querySelector("svg.outline")!;
    expect(svg.getAttribute("viewBox")).toBe("0 0 256 256");
    expect(svg.getAttribute("data-polygons")).toBe("1");
    expect(svg.querySelector("path")!.getAttribute("d")).toBe(outlinePath(square));
    expect(svg.hasAttribute("hidden")).toBe(false);
    expect(outlineShown()).toBe(true);
    setOutlineShown(false);
    expect(outlineShown()).toBe(false);
    applyOutlineShown(host, false);
    expect(svg.hasAttribute("hidden")).toBe(true);
    expect(outlineSvg(square, 256, 256)).toContain(" hidden"); // a new image starts hidden too
    applyOutlineShown(host, true);
    expect(svg.hasAttribute("hidden")).toBe(false);
  });

  it("is drawn on a step's before image, and a refusal is said in words", () => {
    const step: StepPublic = {
      id: 1, index: 0, status: "ok", coverage_before: 0.6, coverage_after: 0.7, action_px: [1, 2, 3, 4],
      action_table_m: null, noise_px: null, reward: 0.2, peak_force_n: 2, travel_m: 0.1, stop_reason: "force",
      error: null, timings_s: null, before_url: "/b.png", after_url: "/a.png", replay: false,
      outline: square, refusal: "the fabric touches the image's edge",
    };
    const host = document.createElement("div");
    host.innerHTML = stepHtml(step, 256);
    expect(host.querySelector("figure .img-wrap canvas.before + svg.outline path")).not.toBeNull();
    expect(host.querySelector(".step-refusal")!.textContent).toBe("the fabric touches the image's edge");
    host.innerHTML = stepHtml({ ...step, outline: null, refusal: null }, 256);
    expect(host.querySelector("svg.outline")).toBeNull();
    expect(host.querySelector(".step-refusal")).toBeNull();
    expect(refusalText("too dark")).toBe("Perception refused this picture: too dark");
    expect(refusalText(null)).toBe("");
  });

  it("says a trial stopped to do no harm was stopped, not that perception refused it", () => {
    const why = "stopped: 2 operations in a row lost coverage (0.75 → 0.72 → 0.69)";
    expect(refusalText(why)).toBe("Stopped to do no harm: 2 operations in a row lost coverage (0.75 → 0.72 → 0.69)");
    expect(refusalTitle(why)).not.toMatch(/perception/i);
    expect(refusalTitle("too dark")).toMatch(/perception/);
    expect(refusalText("the fabric stopped: at the edge")).toBe("Perception refused this picture: the fabric stopped: at the edge");
    const host = document.createElement("div");
    host.innerHTML = stepHtml({ ...stepOf(), refusal: why }, 256);
    expect(host.querySelector(".step-refusal")!.getAttribute("title")).not.toMatch(/perception/i);
    expect(host.querySelector(".step-facts dt:last-of-type")!.textContent).toBe("Stopped");
  });
});
