// The fabric mask's outline over an image (issue 21): what perception took for the cloth,
// drawn so that a demonstrator or a supervisor sees at once when it is wrong. The API sends it
// as polygons of [x, y] image pixels (an image's `outline`, a step's for its before image);
// it is drawn as an SVG path over the image's canvas, in image pixels, so it scales with it.

const STORE = "flatcell.outline"; // "off" hides outlines on every page, anything else shows them

/** The polygons as one SVG path ("M x y L … Z" per polygon, at pixel centres), or "" when
 * there is nothing to draw. Only finite numbers get into it: the path is safe as markup. */
export function outlinePath(outline: unknown): string {
  if (!Array.isArray(outline)) return "";
  const parts: string[] = [];
  for (const poly of outline) {
    if (!Array.isArray(poly)) continue;
    const pts = poly.filter(
      (p): p is [number, number] => Array.isArray(p) && p.length >= 2 && Number.isFinite(p[0]) && Number.isFinite(p[1]),
    );
    if (pts.length < 2) continue;
    parts.push(`M${pts.map(([x, y]) => `${+x + 0.5} ${+y + 0.5}`).join("L")}Z`);
  }
  return parts.join("");
}

/** How many polygons of the outline get drawn. */
export function outlineCount(outline: unknown): number {
  return outlinePath(outline).split("M").length - 1;
}

/**
 * An <svg class="outline"> laid over an image `width`×`height` pixels (its parent positions
 * it), or "" without an outline. `hidden` when outlines are switched off.
 */
export function outlineSvg(outline: unknown, width: number, height: number, shown = outlineShown()): string {
  const d = outlinePath(outline);
  if (!d || !(width > 0) || !(height > 0)) return "";
  return `<svg class="outline" viewBox="0 0 ${+width} ${+height}" preserveAspectRatio="none" aria-hidden="true" data-polygons="${outlineCount(outline)}"${shown ? "" : " hidden"}><path d="${d}"/></svg>`;
}

/** Whether outlines are shown (the toggle's state, kept for the next page and visit). */
export function outlineShown(): boolean {
  try {
    return localStorage.getItem(STORE) !== "off";
  } catch {
    return true;
  }
}

export function setOutlineShown(shown: boolean): void {
  try {
    localStorage.setItem(STORE, shown ? "on" : "off");
  } catch {
    // no storage (a private window): the toggle still works on this page
  }
}

/** Show or hide every outline under `root`, as the toggle says. */
export function applyOutlineShown(root: ParentNode, shown: boolean): void {
  for (const svg of root.querySelectorAll<SVGElement>("svg.outline")) svg.toggleAttribute("hidden", !shown);
}

/** How a trial stopped to do no harm words its reason (status "stopped"): "stopped: …". */
const STOPPED = "stopped: ";

/** Whether a refusal is a do-no-harm stop rather than perception's refusal of a picture. */
export function isStopped(reason: string | null | undefined): boolean {
  return !!reason && reason.startsWith(STOPPED);
}

/** The line a refusal gets: perception would not act on the picture, or the trial was
 * stopped to do no harm; and why. */
export function refusalText(reason: string | null | undefined): string {
  if (!reason) return "";
  return isStopped(reason)
    ? `Stopped to do no harm: ${reason.slice(STOPPED.length)}`
    : `Perception refused this picture: ${reason}`;
}

/** A refusal's tooltip: what it meant for the trial. */
export function refusalTitle(reason: string | null | undefined): string {
  if (!reason) return "";
  return isStopped(reason)
    ? "the trial was stopped to do no harm: it kept making the cloth worse"
    : "perception would not act on the picture: the trial stopped there";
}
