// Drawing a step's images: the fabric, and on the before image the two chosen points, at the
// server's image size and in its colours (GET /api/config).
import { ApiError, loadImage } from "./api";
import type { RGB, UiConfig } from "./types";

/** A colour from the server as CSS. */
export function css(c: RGB, alpha = 1): string {
  return alpha >= 1 ? `rgb(${c.r},${c.g},${c.b})` : `rgba(${c.r},${c.g},${c.b},${alpha})`;
}

export interface Point {
  x: number;
  y: number;
}

/**
 * The left and right points of action_px = [x_left, y_left, x_right, y_right] (pixels of an
 * image `imagePx` a side) on a canvas `canvasPx` wide; null unless there are four finite numbers.
 */
export function stepMarks(actionPx: unknown, imagePx: number, canvasPx = imagePx): { left: Point; right: Point } | null {
  if (!Array.isArray(actionPx) || actionPx.length < 4) return null;
  const v = actionPx.slice(0, 4);
  if (!v.every((n): n is number => typeof n === "number" && Number.isFinite(n))) return null;
  const s = canvasPx / imagePx;
  return { left: { x: v[0] * s, y: v[1] * s }, right: { x: v[2] * s, y: v[3] * s } };
}

export function drawMarks(ctx: CanvasRenderingContext2D, marks: { left: Point; right: Point }, colours: UiConfig["colours"]): void {
  const { left, right } = marks;
  ctx.strokeStyle = css(colours.pair_line, 0.9);
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(left.x, left.y);
  ctx.lineTo(right.x, right.y);
  ctx.stroke();
  for (const [p, colour] of [
    [left, colours.left],
    [right, colours.right],
  ] as const) {
    ctx.beginPath();
    ctx.arc(p.x, p.y, 5, 0, 2 * Math.PI);
    ctx.fillStyle = css(colour);
    ctx.fill();
    ctx.strokeStyle = "#fff";
    ctx.lineWidth = 1.5;
    ctx.stroke();
  }
}

/** A failure worth another try: the network, a busy server (5xx, 429) or a decode that gave up. */
export function transient(e: unknown): boolean {
  return !(e instanceof ApiError) || e.status >= 500 || e.status === 429;
}

/**
 * Fetch an image with the key and draw it; the before image gets the points. Marks the canvas
 * data-loaded="1" when drawn, data-error with the reason when it could not be. A transient
 * failure is tried again (after 0.5, 1 and 2 s): a busy 2-core cell must not leave a blank step.
 */
export async function drawStepImage(
  canvas: HTMLCanvasElement, url: string, cfg: UiConfig, actionPx?: unknown,
  retryMs: readonly number[] = [500, 1000, 2000],
): Promise<void> {
  for (let attempt = 0; ; attempt++) {
    try {
      const img = await loadImage(url);
      const ctx = canvas.getContext("2d");
      if (ctx) {
        ctx.imageSmoothingEnabled = false;
        ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
        const marks = actionPx === undefined ? null : stepMarks(actionPx, cfg.image_size, canvas.width);
        if (marks) drawMarks(ctx, marks, cfg.colours);
      }
      URL.revokeObjectURL(img.src);
      delete canvas.dataset.error;
      canvas.dataset.loaded = "1";
      return;
    } catch (e) {
      const message = e instanceof Error ? e.message || e.name : String(e);
      canvas.dataset.error = message;
      canvas.title = message;
      if (attempt >= retryMs.length || !transient(e)) return;
      await new Promise((r) => setTimeout(r, retryMs[attempt]));
    }
  }
}
