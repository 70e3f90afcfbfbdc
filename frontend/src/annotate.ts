// The annotate page: one leased image, two clicks (left green, right red), Enter to submit.
import { ApiError, loadImage, postJson } from "./api";
import { headerHtml } from "./html";
import { actionFor, type Mode, SKIP_REASONS } from "./keys";
import * as sel from "./selection";
import { css } from "./stepdraw";
import type { Candidate, Me, NextResponse, Progress, Task, UiConfig } from "./types";

const ZOOM = 3; // images drawn at three times their size (a 256-px image at 768 px)

interface Loaded {
  task: Task;
  img: HTMLImageElement;
}

/** Mount the page; `nav` is header links (trusted HTML). Returns a function that unmounts it. */
export function mountAnnotate(root: HTMLElement, me: Me, cfg: UiConfig, logout: () => void, nav = ""): () => void {
  const side = ZOOM * cfg.image_size;
  const { colours } = cfg;
  root.innerHTML = `
    ${headerHtml(me, "annotate", nav, `<span id="counts" class="counts"></span>`)}
    <main class="annotate">
      <canvas id="view" width="${side}" height="${side}" tabindex="0" aria-label="fabric image"></canvas>
      <aside>
        <p id="status" role="status">Loading…</p>
        <div id="skipbar" hidden>
          <p>Skip because:</p>
          <ol>${SKIP_REASONS.map((r, i) => `<li><button type="button" data-reason="${i}">${i + 1} ${r}</button></li>`).join("")}</ol>
          <p class="hint">Esc cancels</p>
        </div>
        <div class="buttons">
          <button id="submit" type="button">Submit (Enter)</button>
          <button id="back" type="button">Undo (Backspace)</button>
          <button id="skip" type="button">Skip (S)</button>
        </div>
        <dl class="help">
          <dt>Click</dt><dd>left point (green), then right point (red); snaps to the nearest candidate</dd>
          <dt>Enter</dt><dd>submit and go to the next image</dd>
          <dt>Backspace</dt><dd>remove the last point; with none, undo the last submission</dd>
          <dt>S</dt><dd>skip with a reason</dd>
          <dt>Arrows, Space</dt><dd>move the cursor between candidates and pick one</dd>
        </dl>
      </aside>
    </main>`;
  const canvas = root.querySelector<HTMLCanvasElement>("#view")!;
  const ctx = canvas.getContext("2d")!;
  const status = root.querySelector<HTMLElement>("#status")!;
  const counts = root.querySelector<HTMLElement>("#counts")!;
  const skipbar = root.querySelector<HTMLElement>("#skipbar")!;

  let current: Loaded | null = null;
  let next: Promise<Loaded | null> | null = null;
  let selection: sel.Selection = sel.empty;
  let cursor: Candidate | null = null;
  let shownAt = performance.now();
  let mode: Mode = "label";
  let busy = false;

  const say = (text: string, error = false) => {
    status.textContent = text;
    status.classList.toggle("error", error);
  };

  const showCounts = (p: Progress) => {
    counts.textContent = `done ${p.labelled} · skipped ${p.skipped} · remaining ${p.remaining}`;
    counts.dataset.labelled = String(p.labelled);
    counts.dataset.skipped = String(p.skipped);
    counts.dataset.remaining = String(p.remaining);
  };

  async function fetchTask(exclude: number[]): Promise<Loaded | null> {
    const res = await postJson<NextResponse>("/api/annotation/next", { exclude });
    showCounts(res.progress);
    if (!res.task) return null;
    return { task: res.task, img: await loadImage(res.task.image.png_url) };
  }

  function prefetch(): void {
    next = current ? fetchTask([current.task.image.id]).catch(() => null) : null;
  }

  function show(loaded: Loaded | null): void {
    current = loaded;
    selection = sel.empty;
    cursor = null;
    shownAt = performance.now();
    canvas.dataset.imageId = loaded ? String(loaded.task.image.id) : "";
    if (!loaded) say("Nothing left to label. Thank you!");
    else say(`Image ${loaded.task.image.id}: click the left point.`);
    draw();
  }

  function draw(): void {
    ctx.fillStyle = "#111";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!current) return;
    const { img, task } = current;
    const scale = canvas.width / task.image.width; // image pixels to canvas pixels
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
    const cx = task.image.centroid_x * scale;
    ctx.setLineDash([6, 6]);
    ctx.strokeStyle = "rgba(255,255,255,0.35)";
    ctx.beginPath();
    ctx.moveTo(cx, 0);
    ctx.lineTo(cx, canvas.height);
    ctx.stroke();
    ctx.setLineDash([]);
    for (const c of task.image.candidates) {
      ctx.beginPath();
      ctx.arc(c.x * scale, c.y * scale, 4, 0, 2 * Math.PI);
      ctx.strokeStyle = css(c.side === "left" ? colours.left : colours.right, 0.9);
      ctx.lineWidth = 2;
      ctx.stroke();
    }
    const { left, right } = selection;
    if (left && right) {
      ctx.strokeStyle = css(colours.pair_line);
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(left.x * scale, left.y * scale);
      ctx.lineTo(right.x * scale, right.y * scale);
      ctx.stroke();
    }
    for (const [c, colour] of [
      [left, colours.left],
      [right, colours.right],
    ] as const) {
      if (!c) continue;
      ctx.beginPath();
      ctx.arc(c.x * scale, c.y * scale, 10, 0, 2 * Math.PI);
      ctx.fillStyle = css(colour);
      ctx.fill();
      ctx.strokeStyle = "#fff";
      ctx.stroke();
    }
    if (cursor) {
      ctx.beginPath();
      ctx.arc(cursor.x * scale, cursor.y * scale, 13, 0, 2 * Math.PI);
      ctx.strokeStyle = css(colours.pair_line);
      ctx.lineWidth = 3;
      ctx.stroke();
    }
    canvas.dataset.left = left ? String(left.id) : "";
    canvas.dataset.right = right ? String(right.id) : "";
  }

  function prompt(): void {
    if (!current) return;
    if (!selection.left) say(`Image ${current.task.image.id}: click the left point.`);
    else if (!selection.right) say("Now the right point.");
    else say("Enter submits; click again to move a point.");
  }

  async function guarded(work: () => Promise<void>): Promise<void> {
    if (busy) return;
    busy = true;
    try {
      await work();
    } catch (e) {
      say(e instanceof ApiError ? e.message : String(e), true);
      if (e instanceof ApiError && e.status === 409) await advance();
    } finally {
      busy = false;
    }
  }

  async function advance(): Promise<void> {
    const upcoming = next ? await next : null;
    show(upcoming ?? (await fetchTask([])));
    prefetch();
  }

  const leadTime = () => Math.round(performance.now() - shownAt) / 1000;

  async function submit(): Promise<void> {
    if (!current) return;
    if (!sel.isComplete(selection)) {
      say(selection.left ? "Pick the right point first." : "Pick the left point first.", true);
      return;
    }
    await guarded(async () => {
      await postJson("/api/annotation/submit", {
        lease_token: current!.task.lease_token,
        left_candidate_id: selection.left!.id,
        right_candidate_id: selection.right!.id,
        lead_time_s: leadTime(),
      });
      await advance();
    });
  }

  async function skip(reason: string): Promise<void> {
    if (!current) return;
    await guarded(async () => {
      await postJson("/api/annotation/skip", {
        lease_token: current!.task.lease_token,
        reason,
        lead_time_s: leadTime(),
      });
      await advance();
    });
  }

  async function back(): Promise<void> {
    if (current && !sel.isEmpty(selection)) {
      selection = sel.removeLast(selection);
      draw();
      prompt();
      return;
    }
    await guarded(async () => {
      const res = await postJson<{ task: Task | null }>("/api/annotation/undo");
      if (!res.task) {
        say("Undone; that image is now with someone else.");
        return;
      }
      const held = current;
      const loaded = { task: res.task, img: await loadImage(res.task.image.png_url) };
      next = Promise.resolve(held); // the image on screen stays leased to us: it comes next
      show(loaded);
      say(`Undone: image ${loaded.task.image.id} is back; label it again.`);
    });
  }

  function setMode(m: Mode): void {
    mode = m;
    skipbar.hidden = m !== "skip";
  }

  canvas.addEventListener("click", (ev) => {
    if (!current || mode !== "label") return;
    const rect = canvas.getBoundingClientRect();
    const x = ((ev.clientX - rect.left) / rect.width) * current.task.image.width;
    const y = ((ev.clientY - rect.top) / rect.height) * current.task.image.height;
    selection = sel.click(selection, current.task.image.candidates, x, y);
    draw();
    prompt();
  });

  const onKey = (ev: KeyboardEvent) => {
    if (ev.target instanceof HTMLInputElement || !root.isConnected) return;
    const action = actionFor(ev.key, mode);
    if (!action) return;
    ev.preventDefault();
    switch (action.type) {
      case "submit":
        void submit();
        break;
      case "back":
        void back();
        break;
      case "skip":
        if (current) setMode("skip");
        break;
      case "cancel":
        setMode("label");
        break;
      case "reason":
        setMode("label");
        void skip(SKIP_REASONS[action.index]);
        break;
      case "move":
        if (!current) break;
        cursor = cursor
          ? sel.step(current.task.image.candidates, cursor, action.dx, action.dy)
          : sel.nearest(current.task.image.candidates, current.task.image.centroid_x, current.task.image.height / 2);
        draw();
        break;
      case "pick":
        if (current && cursor) {
          selection = sel.pick(selection, cursor);
          draw();
          prompt();
        }
        break;
    }
  };
  document.addEventListener("keydown", onKey);

  root.querySelector("#submit")!.addEventListener("click", () => void submit());
  root.querySelector("#back")!.addEventListener("click", () => void back());
  root.querySelector("#skip")!.addEventListener("click", () => current && setMode("skip"));
  skipbar.querySelectorAll<HTMLButtonElement>("button[data-reason]").forEach((b) =>
    b.addEventListener("click", () => {
      setMode("label");
      void skip(SKIP_REASONS[Number(b.dataset.reason)]);
    }),
  );
  root.querySelector("#logout")!.addEventListener("click", logout);

  void guarded(async () => {
    show(await fetchTask([]));
    prefetch();
  });

  return () => document.removeEventListener("keydown", onKey);
}
