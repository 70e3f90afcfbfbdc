import { describe, expect, it } from "vitest";
import { route } from "./routes";

describe("routes", () => {
  it("lands supervisors and admins on the dashboard, demonstrators on annotate", () => {
    expect(route("", "supervisor")).toEqual({ page: "dashboard", hash: "#/dashboard" });
    expect(route("", "admin")).toEqual({ page: "dashboard", hash: "#/dashboard" });
    expect(route("", "demonstrator")).toEqual({ page: "annotate", hash: "#/annotate" });
    expect(route("#/nowhere", "supervisor").page).toBe("dashboard");
  });

  it("lets supervisors go to the annotate page and back", () => {
    expect(route("#/annotate", "supervisor").page).toBe("annotate");
    expect(route("#/dashboard/", "supervisor").page).toBe("dashboard");
  });

  it("tells demonstrators the dashboard is not theirs, keeping the address", () => {
    expect(route("#/dashboard", "demonstrator")).toEqual({ page: "forbidden", hash: "#/dashboard" });
    expect(route("#/annotate", "demonstrator").page).toBe("annotate");
  });
});
