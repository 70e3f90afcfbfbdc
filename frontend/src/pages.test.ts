import { describe, expect, it } from "vitest";
import { keyRow, keyState, secondKeyWarning } from "./keyspage";
import { reviewQuery } from "./review";
import { forbiddenText, navHtml, route } from "./routes";

describe("the supervisors' and admins' pages", () => {
  it("routes review and data to supervisors and admins, keys to admins only", () => {
    expect(route("#/review", "supervisor").page).toBe("review");
    expect(route("#/data", "admin").page).toBe("data");
    expect(route("#/keys", "admin").page).toBe("keys");
    expect(route("#/keys", "supervisor")).toEqual({ page: "forbidden", hash: "#/keys" });
    expect(route("#/review", "demonstrator").page).toBe("forbidden");
    expect(forbiddenText("#/keys")).toBe("The keys page is for admins");
    expect(forbiddenText("#/dashboard")).toBe("The dashboard is for supervisors");
  });

  it("links each role to its pages, not the one it is on", () => {
    const ids = (html: string) => [...html.matchAll(/id="(nav-[a-z]+)"/g)].map((m) => m[1]);
    expect(ids(navHtml("admin", "dashboard"))).toEqual(["nav-review", "nav-data", "nav-keys", "nav-annotate"]);
    expect(ids(navHtml("supervisor", "review"))).toEqual(["nav-dashboard", "nav-data", "nav-annotate"]);
    expect(navHtml("demonstrator", "annotate")).toBe("");
  });

  it("asks for the filtered labels", () => {
    expect(reviewQuery({ annotator: "", source: "", pendingOnly: true }, 0)).toBe("/api/annotations?kind=label&limit=60&offset=0&review=pending");
    expect(reviewQuery({ annotator: "3", source: "oracle", pendingOnly: false }, 60)).toBe("/api/annotations?kind=label&limit=60&offset=60&annotator_id=3&source=oracle");
  });

  it("lists a key without its secret, revoked keys without a revoke button", () => {
    const k = { prefix: "ab12cd34", annotator: { id: 1, name: "<ada>", role: "admin" as const }, created_at: "2026-01-01T00:00:00+00:00", revoked_at: null, last_used_at: null };
    expect(keyState(k)).toBe("unused");
    expect(keyState({ ...k, last_used_at: "2026-01-02T00:00:00+00:00" })).toBe("live");
    expect(keyState({ ...k, revoked_at: "2026-01-02T00:00:00+00:00" })).toBe("revoked");
    expect(keyRow(k)).toContain("&#60;ada&#62;");
    expect(keyRow(k)).toContain("never");
    expect(keyRow(k)).toContain('class="revoke"');
    expect(keyRow({ ...k, revoked_at: "2026-01-02T00:00:00+00:00" })).not.toContain('class="revoke"');
  });
});

describe("a second key for a name", () => {
  it("is said out loud, with the live keys it joins", () => {
    expect(secondKeyWarning("alex", [])).toBeNull();
    const w = secondKeyWarning("alex", ["ab12cd34"])!;
    expect(w).toContain("alex already has a live key (fc_ab12cd34_…)");
    expect(w).toContain("revoke");
    expect(secondKeyWarning("alex", ["a", "b"])).toContain("2 live keys (fc_a_…, fc_b_…)");
  });
});
