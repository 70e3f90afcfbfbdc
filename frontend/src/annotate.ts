// The annotate page: one leased image, two clicks (left green, right red), Enter to submit.
import { ApiError, getJson, loadImage, postJson } from "./api";
import { headerHtml } from "./html";
import { actionFor, type Mode, SKIP_REASONS } from "./keys";
import { type Execution, GIVE_UP_MS, isFinal, pollDelay, resultHeading, resultLine, rewardTone, type Suggestion, suggestionState } from "./labelresult";
import * as sel from "./selection";
import { applyOutlineShown, outlineShown, outlineSvg, refusalText, setOutlineShown } from "./outline";
import { css } from "./stepdraw";
import type { AnnotationPublic, Candidate, Me, NextResponse, Progress, Task, UiConfig, UndoResponse } from "./types";

const ZOOM = 3; // images drawn at three times their size (a 256-px image at 768 px)
const EMPTY_POLL_MS = 3000; // "Nothing left": look for new images this often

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
      <div class="view-wrap"><canvas id="view" width="${side}" height="${side}" tabindex="0" aria-label="fabric image"></canvas></div>
      <aside>
        <p class="hint" id="arms">Left arm: green points, left of the dashed line · right arm: red, right of it. A good pair sits on flat cloth either side of the worst fold, so pulling apart opens it.</p>
        <p id="status" role="status">Loading…</p>
        <p id="refusal" class="warning" role="alert" hidden></p>
        <label class="outline-toggle"><input type="checkbox" id="outline-toggle"${outlineShown() ? " checked" : ""} /> fabric outline (O): the mask perception found</label>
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
        <section id="result" class="label-result" hidden aria-live="polite">
          <h3 id="result-title">Your last label: waiting for the cell</h3>
          <div class="thumbs"><img id="result-before" alt="before"><span>→</span><img id="result-after" alt="after"></div>
          <p id="result-line"></p>
        </section>
        <dl class="help">
          <dt>Click</dt><dd>left point (green), then right point (red); snaps to the nearest candidate</dd>
          <dt>Enter</dt><dd>submit and go to the next image</dd>
          <dt>Dashed rings</dt><dd>a policy's suggested pair, already picked: Enter accepts it, a click replaces the nearer point</dd>
          <dt>Backspace</dt><dd>remove the last point you set; with none of yours on screen (no points, or a suggestion as it came), undo the last submission (its points come back)</dd>
          <dt>O</dt><dd>show or hide the fabric outline (blue, dashed): where it misses the cloth, perception is wrong; skip the image as unclear</dd>
          <dt>S</dt><dd>skip with a reason</dd>
          <dt>Arrows, Space</dt><dd>move the cursor between candidates and pick one</dd>
        </dl>
      </aside>
    </main>`;
  const canvas = root.querySelector<HTMLCanvasElement>("#view")!;
  const viewWrap = root.querySelector<HTMLElement>(".view-wrap")!;
  const refusalEl = root.querySelector<HTMLElement>("#refusal")!;
  const outlineToggle = root.querySelector<HTMLInputElement>("#outline-toggle")!;
  const ctx = canvas.getContext("2d")!;
  const status = root.querySelector<HTMLElement>("#status")!;
  const counts = root.querySelector<HTMLElement>("#counts")!;
  const skipbar = root.querySelector<HTMLElement>("#skipbar")!;
  const resultBox = root.querySelector<HTMLElement>("#result")!;
  const resultLineEl = root.querySelector<HTMLElement>("#result-line")!;
  const resultTitle = root.querySelector<HTMLElement>("#result-title")!;
  const resultBefore = root.querySelector<HTMLImageElement>("#result-before")!;
  const resultAfter = root.querySelector<HTMLImageElement>("#result-after")!;
  const buttons = ["#submit", "#back", "#skip"].map((q) => root.querySelector<HTMLButtonElement>(q)!);

  let current: Loaded | null = null;
  let next: Promise<Loaded | null> | null = null;
  let selection: sel.Selection = sel.empty;
  let cursor: Candidate | null = null;
  let shownAt = performance.now();
  let mode: Mode = "label";
  let busy = false;
  let suggestion: Suggestion | null = null;
  let emptyTimer: number | undefined;
  let resultFor = 0; // the annotation whose result is shown or awaited
  let mounted = true;
  let pending: Promise<unknown> = Promise.resolve(); // the last submit, until it is answered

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

  /** Ask for the image after the one on screen; after `first` (a submit still on its way,
   * so the server cannot hand the submitted image back). */
  function prefetch(first: Promise<unknown> = Promise.resolve()): void {
    const id = current?.task.image.id;
    next = id === undefined ? null : first.catch(() => null).then(() => fetchTask([id])).catch(() => null);
  }

  function show(loaded: Loaded | null, points: sel.Selection = sel.empty): void {
    current = loaded;
    selection = points;
    cursor = null;
    shownAt = performance.now();
    suggestion = loaded?.task.suggestion ?? null;
    if (suggestion && sel.isEmpty(points) && loaded) {
      const byId = new Map(loaded.task.image.candidates.map((c) => [c.id, c]));
      const l = byId.get(suggestion.left_candidate_id);
      const r = byId.get(suggestion.right_candidate_id);
      if (l && r) selection = sel.suggested(l, r);
      else suggestion = null;
    }
    canvas.dataset.imageId = loaded ? String(loaded.task.image.id) : "";
    showOutline(loaded);
    canvas.dataset.suggested = suggestion ? "true" : "";
    for (const b of buttons) b.disabled = !loaded && b.id !== "back";
    window.clearTimeout(emptyTimer);
    if (!loaded) {
      say("Nothing left to label. Thank you! New images will appear here as they arrive.");
      emptyTimer = window.setTimeout(() => void lookAgain(), EMPTY_POLL_MS);
    } else if (suggestion) say(suggestionState(suggestion, selection.left?.id ?? null, selection.right?.id ?? null));
    else say(`Image ${loaded.task.image.id}: click the left point.`);
    draw();
  }

  /** The image's mask outline over the canvas, and perception's refusal when there is one. */
  function showOutline(loaded: Loaded | null): void {
    viewWrap.querySelector("svg.outline")?.remove();
    const image = loaded?.task.image;
    if (image) viewWrap.insertAdjacentHTML("beforeend", outlineSvg(image.outline, image.width, image.height, outlineToggle.checked));
    refusalEl.textContent = refusalText(image?.refusal);
    refusalEl.hidden = !image?.refusal;
  }

  function toggleOutline(shown: boolean): void {
    outlineToggle.checked = shown;
    setOutlineShown(shown);
    applyOutlineShown(viewWrap, shown);
  }

  /** With nothing left: ask again now and then (a generate job may have added images). */
  async function lookAgain(): Promise<void> {
    if (!mounted || current) return;
    if (busy) {
      emptyTimer = window.setTimeout(() => void lookAgain(), EMPTY_POLL_MS);
      return;
    }
    try {
      const loaded = await fetchTask([]);
      if (!mounted || current) return;
      if (loaded) {
        show(loaded);
        prefetch();
        return;
      }
    } catch {
      // the server is away: try again later
    }
    emptyTimer = window.setTimeout(() => void lookAgain(), EMPTY_POLL_MS);
  }

  async function watchResult(annotationId: number, url: string): Promise<void> {
    resultFor = annotationId;
    const started = performance.now();
    resultBox.hidden = false;
    resultBox.dataset.status = "queued";
    resultBox.dataset.annotationId = String(annotationId);
    resultLineEl.textContent = "waiting for the cell…";
    resultTitle.textContent = resultHeading("queued");
    resultBefore.removeAttribute("src");
    resultAfter.removeAttribute("src");
    while (mounted && resultFor === annotationId && performance.now() - started < GIVE_UP_MS) {
      let e: Execution;
      try {
        e = await getJson<Execution>(url);
      } catch {
        await new Promise((r) => setTimeout(r, 2000));
        continue;
      }
      if (resultFor !== annotationId) return; // a newer label took the panel
      resultLineEl.textContent = resultLine(e);
      resultTitle.textContent = resultHeading(e.status);
      resultBox.dataset.status = e.status;
      resultBox.dataset.tone = rewardTone(e);
      if (isFinal(e.status)) {
        const [b, a] = await Promise.all([
          e.before_url ? loadImage(e.before_url).catch(() => null) : null,
          e.after_url ? loadImage(e.after_url).catch(() => null) : null,
        ]);
        if (resultFor !== annotationId) return;
        if (b) resultBefore.src = b.src;
        if (a) resultAfter.src = a.src;
        resultBox.dataset.reward = e.reward === null ? "" : String(e.reward);
        return;
      }
      await new Promise((r) => setTimeout(r, pollDelay(performance.now() - started)));
    }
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
    if (suggestion) {
      const byId = new Map(task.image.candidates.map((c) => [c.id, c]));
      ctx.setLineDash([4, 4]);
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 2;
      for (const id of [suggestion.left_candidate_id, suggestion.right_candidate_id]) {
        const c = byId.get(id);
        if (!c) continue;
        ctx.beginPath();
        ctx.arc(c.x * scale, c.y * scale, 16, 0, 2 * Math.PI);
        ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    canvas.dataset.left = left ? String(left.id) : "";
    canvas.dataset.right = right ? String(right.id) : "";
  }

  function prompt(): void {
    if (!current) return;
    if (suggestion && sel.isComplete(selection)) {
      say(suggestionState(suggestion, selection.left!.id, selection.right!.id));
      return;
    }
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
    // The next image (prefetched) goes on screen at once; the label is sent beside it, and a
    // refusal (an expired lease) is reported when it comes back.
    const imageId = current.task.image.id;
    const posting = postJson<AnnotationPublic>("/api/annotation/submit", {
      lease_token: current.task.lease_token,
      left_candidate_id: selection.left!.id,
      right_candidate_id: selection.right!.id,
      lead_time_s: leadTime(),
      suggestion,
    });
    pending = posting.catch(() => null);
    await guarded(async () => {
      const upcoming = next ? await next : null;
      show(upcoming ?? (await pending.then(() => fetchTask([]))));
      prefetch(pending);
    });
    try {
      const label = await posting;
      if (label.execution_url) void watchResult(label.id, label.execution_url);
    } catch (e) {
      say(`Image ${imageId} was not saved: ${e instanceof ApiError ? e.message : String(e)}`, true);
    }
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

  /** Backspace: remove the last point the user set; with none of theirs on screen (no points,
   * or a suggestion as it came), undo one submission. A held key (auto-repeat) never undoes,
   * and the undone label's points come back on screen (as the user's), so the next Backspaces
   * remove them before another undo can happen. */
  async function back(repeat = false): Promise<void> {
    if (current && sel.backspace(selection) === "remove") {
      selection = sel.removeLast(selection);
      if (suggestion && !sel.isComplete(selection)) say(`Image ${current.task.image.id}: ${selection.left ? "now the right point" : "click the left point"}.`);
      draw();
      if (!suggestion || sel.isComplete(selection)) prompt();
      return;
    }
    if (repeat) return;
    await guarded(async () => {
      await pending; // undo the label just submitted, not the one before it
      const res = await postJson<UndoResponse>("/api/annotation/undo");
      if (res.progress) showCounts(res.progress);
      const u = res.undone;
      const what = u.kind === "skip" ? `your skip (${u.skip_reason ?? "no reason"})` : "your label";
      if (!res.task) {
        say(`Undone ${what} of image ${u.image_id}; that image is now with someone else.`);
        return;
      }
      const held = current;
      const loaded = { task: res.task, img: await loadImage(res.task.image.png_url) };
      if (held) next = Promise.resolve(held); // the image on screen stays leased to us: it comes next
      const byId = new Map(loaded.task.image.candidates.map((c) => [c.id, c]));
      const l = u.left ? (byId.get(u.left.id) ?? null) : null;
      const r = u.right ? (byId.get(u.right.id) ?? null) : null;
      show(loaded, { left: l, right: r, last: r ? "right" : l ? "left" : null });
      say(
        u.kind === "skip"
          ? `Undone ${what} of image ${u.image_id}: it is back; label it.`
          : `Undone ${what} of image ${u.image_id}: its points are back; move one, Enter resubmits, Backspace removes them.`,
      );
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
        void back(ev.repeat);
        break;
      case "skip":
        if (current) setMode("skip");
        break;
      case "outline":
        toggleOutline(!outlineToggle.checked);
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

  outlineToggle.addEventListener("change", () => {
    toggleOutline(outlineToggle.checked);
    canvas.focus(); // the keys (Enter, Backspace, Space) are the image's again
  });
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

  return () => {
    mounted = false;
    window.clearTimeout(emptyTimer);
    document.removeEventListener("keydown", onKey);
  };
}
