import { describe, expect, it } from "vitest";
import { actionFor, SKIP_REASONS } from "./keys";

describe("keyboard map", () => {
  it("maps the labelling keys", () => {
    expect(actionFor("Enter", "label")).toEqual({ type: "submit" });
    expect(actionFor("Backspace", "label")).toEqual({ type: "back" });
    expect(actionFor("s", "label")).toEqual({ type: "skip" });
    expect(actionFor("S", "label")).toEqual({ type: "skip" });
    expect(actionFor("o", "label")).toEqual({ type: "outline" });
    expect(actionFor("O", "skip")).toBeNull(); // in the skip choice only reasons and Esc
    expect(actionFor(" ", "label")).toEqual({ type: "pick" });
    expect(actionFor("ArrowUp", "label")).toEqual({ type: "move", dx: 0, dy: -1 });
    expect(actionFor("x", "label")).toBeNull();
  });

  it("in the skip choice, digits pick a reason and Esc cancels", () => {
    expect(actionFor("1", "skip")).toEqual({ type: "reason", index: 0 });
    expect(actionFor(String(SKIP_REASONS.length), "skip")).toEqual({
      type: "reason",
      index: SKIP_REASONS.length - 1,
    });
    expect(actionFor(String(SKIP_REASONS.length + 1), "skip")).toBeNull();
    expect(actionFor("Escape", "skip")).toEqual({ type: "cancel" });
    expect(actionFor("Enter", "skip")).toBeNull();
  });
});
