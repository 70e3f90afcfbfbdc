// Hash routes: supervisors and admins land on the dashboard, demonstrators on the annotate page.
import type { Role } from "./types";

export type Page = "dashboard" | "annotate" | "review" | "data" | "keys" | "forbidden";

export const DASHBOARD = "#/dashboard";
export const ANNOTATE = "#/annotate";
export const REVIEW = "#/review";
export const DATA = "#/data";
export const KEYS = "#/keys";

export function canSupervise(role: Role): boolean {
  return role === "supervisor" || role === "admin";
}

/** The page for a hash and a role, and the hash the address bar should show. */
export function route(hash: string, role: Role): { page: Page; hash: string } {
  const path = hash.replace(/\/+$/, "");
  if (path === ANNOTATE) return { page: "annotate", hash: ANNOTATE };
  if (path === DASHBOARD) return { page: canSupervise(role) ? "dashboard" : "forbidden", hash: DASHBOARD };
  if (path === REVIEW) return { page: canSupervise(role) ? "review" : "forbidden", hash: REVIEW };
  if (path === DATA) return { page: canSupervise(role) ? "data" : "forbidden", hash: DATA };
  if (path === KEYS) return { page: role === "admin" ? "keys" : "forbidden", hash: KEYS };
  return canSupervise(role) ? { page: "dashboard", hash: DASHBOARD } : { page: "annotate", hash: ANNOTATE };
}

/** Why a page is not yours (the forbidden page's line). */
export function forbiddenText(hash: string): string {
  return hash === KEYS ? "The keys page is for admins" : hash === DASHBOARD ? "The dashboard is for supervisors" : "This page is for supervisors";
}

/** The header's links for a role, the current page marked; ids nav-<page>. */
export function navHtml(role: Role, current: Page): string {
  const links: [Page, string, string][] = [];
  if (canSupervise(role)) links.push(["dashboard", DASHBOARD, "Dashboard"], ["review", REVIEW, "Review"], ["data", DATA, "Data"]);
  if (role === "admin") links.push(["keys", KEYS, "Keys"]);
  links.push(["annotate", ANNOTATE, "Annotate"]);
  return links
    .filter(([page]) => page !== current)
    .map(([page, hash, text]) => `<a id="nav-${page}" href="${hash}">${text}</a>`)
    .join("");
}
