// Small helpers for building HTML from server data: everything interpolated goes through esc().
import type { Me } from "./types";

export function escapeHtml(s: string): string {
  return s.replace(/[&<>"']/g, (ch) => `&#${ch.charCodeAt(0)};`);
}

/** Any value as escaped text; null and undefined as an en dash. */
export function esc(v: unknown): string {
  return v === null || v === undefined ? "–" : escapeHtml(String(v));
}

/** A fraction 0..1 as a percentage ("72.5%"); missing as an en dash. */
export function pct(v: number | null | undefined, digits = 1): string {
  return typeof v === "number" && Number.isFinite(v) ? `${(v * 100).toFixed(digits)}%` : "–";
}

/**
 * A coverage (covered area over the flat area) as a fraction clamped to 0..1: the core clamps
 * it now, but steps stored before that could read above 1 (a flat cloth seen a little larger).
 */
export function coverageOf(v: number | null | undefined): number | null {
  return typeof v === "number" && Number.isFinite(v) ? Math.min(1, Math.max(0, v)) : null;
}

/** A coverage as a percentage, never above 100% ("62.6%"); missing as an en dash. */
export function coveragePct(v: number | null | undefined, digits = 1): string {
  return pct(coverageOf(v), digits);
}

/** A start as pages name it: its tier, and its cut piece unless it is the paper's square
 * ("buckles", "buckles · circle"). */
export function startText(tier: string, shape: string | null | undefined): string {
  return shape && shape !== "square" ? `${tier} · ${shape}` : tier;
}

/** A coverage change signed, 2 decimals, with a true minus ("−0.31", "+0.10"); missing as an en dash. */
export function signed(v: number | null | undefined, digits = 2): string {
  if (typeof v !== "number" || !Number.isFinite(v)) return "–";
  return v < 0 ? `−${(-v).toFixed(digits)}` : `+${v.toFixed(digits)}`;
}

export function num(v: number | null | undefined, digits: number): string {
  return typeof v === "number" && Number.isFinite(v) ? v.toFixed(digits) : "–";
}

/** An ISO timestamp as local "YYYY-MM-DD HH:MM:SS". */
export function when(iso: string | null | undefined): string {
  if (!iso) return "–";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  const p = (n: number) => String(n).padStart(2, "0");
  return `${d.getFullYear()}-${p(d.getMonth() + 1)}-${p(d.getDate())} ${p(d.getHours())}:${p(d.getMinutes())}:${p(d.getSeconds())}`;
}

/**
 * Every page's header: name and page, `nav` links, who is logged in, then `right` (trusted
 * HTML pushed to the right: a spacer, or the annotate page's counts) and the logout button.
 */
export function headerHtml(me: Me, page: string, nav: string, right = `<span class="spacer"></span>`): string {
  return `
    <header>
      <strong>flatcell</strong> · ${esc(page)}
      <nav>${nav}</nav>
      <span class="who">${esc(me.name)} (${esc(me.role)})</span>
      ${right}
      <button id="logout" type="button">Log out</button>
    </header>`;
}

export function errorMessage(e: unknown): string {
  return e instanceof Error ? e.message : String(e);
}
