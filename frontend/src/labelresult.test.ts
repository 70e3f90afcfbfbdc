import { describe, expect, it } from "vitest";
import { type Execution, isFinal, pollDelay, resultHeading, resultLine, rewardTone, suggestionState } from "./labelresult";

const base: Execution = {
  annotation_id: 7,
  image_id: 3,
  status: "done",
  coverage_before: 0.64,
  coverage_after: 0.91,
  reward: 0.75,
  stop_reason: "force",
  error: null,
  created_at: "2026-12-15T20:00:00+00:00",
  finished_at: "2026-12-15T20:00:03+00:00",
  before_url: "/b.png",
  after_url: "/a.png",
};

describe("the executed result line", () => {
  it("gives coverage before → after and a signed reward", () => {
    expect(resultLine(base)).toBe("image 3: coverage 64% → 91% · reward +0.75");
    expect(resultLine({ ...base, reward: -0.1, coverage_after: 0.6 })).toBe(
      "image 3: coverage 64% → 60% · reward -0.10",
    );
  });

  it("says where a pending or failed one stands", () => {
    expect(resultLine({ ...base, status: "queued" })).toContain("waiting");
    expect(resultLine({ ...base, status: "running" })).toContain("pulling");
    expect(resultLine({ ...base, status: "failed", error: "no start" })).toContain("no start");
    expect(resultLine({ ...base, coverage_after: null, stop_reason: "unreachable" })).toContain("unreachable");
  });

  it("is final once done or failed, and polls fast first", () => {
    expect(isFinal("done") && isFinal("failed") && isFinal("cancelled")).toBe(true);
    expect(resultLine({ ...base, status: "cancelled" })).toContain("undone");
    expect(isFinal("queued") || isFinal("running")).toBe(false);
    expect(pollDelay(0)).toBe(400);
    expect(pollDelay(20_000)).toBe(2000);
  });

  it("tones the reward", () => {
    expect(rewardTone(base)).toBe("good");
    expect(rewardTone({ ...base, reward: 0.2 })).toBe("some");
    expect(rewardTone({ ...base, reward: -0.2 })).toBe("bad");
    expect(rewardTone({ ...base, status: "running" })).toBe("");
  });
});

describe("a suggestion's state", () => {
  const s = { policy: "learned/il@1", left_candidate_id: 1, right_candidate_id: 2 };
  it("says Enter accepts while untouched, and how much was kept once changed", () => {
    expect(suggestionState(s, 1, 2)).toContain("Enter accepts");
    expect(suggestionState(s, 1, 5)).toContain("1 of 2");
    expect(suggestionState(null, 1, 2)).toBe("");
  });
});

describe("the result panel's title", () => {
  it("says executed only once the label was, and where it stands before", () => {
    expect(resultHeading("queued")).toBe("Your last label: waiting for the cell");
    expect(resultHeading("running")).toBe("Your last label: on the cell now");
    expect(resultHeading("done")).toBe("Your last label, executed");
    expect(resultHeading("failed")).toBe("Your last label: not executed");
    expect(resultHeading("cancelled")).toBe("Your last label: not executed");
  });
});
