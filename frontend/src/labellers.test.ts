import { describe, expect, it } from "vitest";
import { agreement, type LabellerRow, labellersTable, suggestions } from "./labellers";

const row: LabellerRow = {
  annotator: { id: 3, name: "dee", role: "demonstrator" },
  labels: 20,
  skips: 2,
  median_lead_time_s: 1.84,
  shared_images: 10,
  pair_agreement: 0.7,
  mean_point_distance_px: 6.25,
  oracle_images: 0,
  oracle_agreement: null,
  oracle_distance_px: null,
  executed: 18,
  mean_reward: 0.612,
  suggested: 10,
  accepted: 6,
  moved: 3,
  replaced: 1,
  mean_moved_px: 4.5,
};

describe("the labellers panel", () => {
  it("shows agreement as share, images and distance, or a dash without shared images", () => {
    expect(agreement(0.7, 10, 6.25)).toBe("70% (10) · 6.3 px");
    expect(agreement(null, 0, null)).toBe("–");
  });

  it("splits the suggestions by what was done with them", () => {
    expect(suggestions(row)).toBe("accepted 60% · moved 30% · replaced 10% · 4.5 px");
    expect(suggestions({ ...row, suggested: 0 })).toBe("–");
  });

  it("has one row per demonstrator, names escaped", () => {
    const html = labellersTable([row, { ...row, annotator: { ...row.annotator, name: "<b>x</b>" } }]);
    expect(html.match(/<tr data-annotator/g)).toHaveLength(2);
    expect(html).toContain("&#60;b&#62;x&#60;/b&#62;");
    expect(html).toContain("0.61");
    expect(labellersTable([])).toContain("No human labels");
  });
});
