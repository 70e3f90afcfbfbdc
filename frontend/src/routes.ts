// Hash routes: supervisors and admins land on the dashboard, demonstrators on the annotate page.
import type { Role } from "./types";

export type Page = "dashboard" | "annotate" | "forbidden";

export const DASHBOARD = "#/dashboard";
export const ANNOTATE = "#/annotate";

export function canSupervise(role: Role): boolean {
  return role === "supervisor" || role === "admin";
}

/** The page for a hash and a role, and the hash the address bar should show. */
export function route(hash: string, role: Role): { page: Page; hash: string } {
  const path = hash.replace(/\/+$/, "");
  if (path === ANNOTATE) return { page: "annotate", hash: ANNOTATE };
  if (path === DASHBOARD) return { page: canSupervise(role) ? "dashboard" : "forbidden", hash: DASHBOARD };
  return canSupervise(role) ? { page: "dashboard", hash: DASHBOARD } : { page: "annotate", hash: ANNOTATE };
}
