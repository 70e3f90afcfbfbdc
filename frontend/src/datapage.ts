// The Data page (supervisors, admins): camera images in by drag and drop, each file with its
// own result; the labelled set out as NPZ (zip) or COCO keypoints.
import { getBlob, postForm } from "./api";
import { errorMessage, esc, headerHtml } from "./html";
import { navHtml } from "./routes";
import type { ListOf, Me, UploadedImage } from "./types";
import { type FileResult, pool, resultOf, resultText, tally } from "./upload";

const ACCEPT = ".png,.jpg,.jpeg,.bmp,image/png,image/jpeg,image/bmp";
const PARALLEL = 2; // uploads in flight at once (decoding and segmenting are the server's CPU)

/** Save a blob under a name, through a temporary link. */
export function saveBlob(blob: Blob, name: string): void {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10_000);
}

export function mountData(root: HTMLElement, me: Me, logout: () => void): () => void {
  root.innerHTML = `
    ${headerHtml(me, "data", navHtml(me.role, "data"))}
    <main class="datapage">
      <section class="panel" id="upload-panel">
        <h2>Images in</h2>
        <p class="muted">Camera images (PNG, JPEG or BMP) go into the labelling queue. Drop many at once; each gets its own result.</p>
        <label class="filters">Fabric type <select id="upload-fabric"><option value="">unknown</option><option>I</option><option>II</option><option>III</option><option>IV</option></select></label>
        <div id="drop" class="drop" tabindex="0" role="button" aria-label="Drop images here or choose files">
          <p>Drop images here, or <label class="link">choose files<input id="files" type="file" multiple accept="${ACCEPT}" hidden /></label></p>
        </div>
        <p id="upload-summary" class="muted" role="status"></p>
        <ul id="upload-results" class="upload-results"></ul>
      </section>
      <section class="panel" id="export-panel">
        <h2>Data out</h2>
        <p class="muted">Live labels that no supervisor rejected, as the networks train on them (NPZ) or for other labelling tools (COCO keypoints).</p>
        <label class="filters"><input id="export-oracle" type="checkbox" /> include simulation-oracle labels</label>
        <div class="buttons">
          <button id="export-npz" type="button">Download NPZ (zip)</button>
          <button id="export-coco" type="button">Download COCO (JSON)</button>
        </div>
        <p id="export-status" class="muted" role="status"></p>
      </section>
    </main>`;
  const q = <T extends HTMLElement>(s: string) => root.querySelector<T>(s)!;
  const drop = q("#drop");
  const input = q<HTMLInputElement>("#files");
  const list = q("#upload-results");
  const summary = q("#upload-summary");
  const exportStatus = q("#export-status");
  let alive = true;

  async function uploadOne(file: File): Promise<FileResult> {
    const form = new FormData();
    form.append("files", file, file.name);
    const fabric = q<HTMLSelectElement>("#upload-fabric").value;
    if (fabric) form.append("fabric", fabric);
    try {
      return resultOf(file.name, await postForm<ListOf<UploadedImage>>("/api/images", form));
    } catch (e) {
      return resultOf(file.name, e instanceof Error ? e : new Error(String(e)));
    }
  }

  async function upload(files: File[]): Promise<void> {
    if (!files.length) return;
    const items = files.map((f) => {
      const li = document.createElement("li");
      li.dataset.name = f.name;
      li.dataset.outcome = "sending";
      li.innerHTML = `<span class="name">${esc(f.name)}</span> <span class="result">sending…</span>`;
      list.prepend(li);
      return { file: f, li };
    });
    summary.textContent = `Sending ${files.length} file${files.length === 1 ? "" : "s"}…`;
    const results = await pool(items, PARALLEL, (it) => uploadOne(it.file), (r, i) => {
      const li = items[i].li;
      li.dataset.outcome = r.outcome;
      if (r.imageId !== null) li.dataset.imageId = String(r.imageId);
      li.querySelector(".result")!.textContent = resultText(r);
    });
    if (!alive) return;
    const t = tally(results);
    summary.textContent = `${t.added} added, ${t.duplicate} already there, ${t.refused} refused`;
  }

  drop.addEventListener("dragover", (ev) => {
    ev.preventDefault();
    drop.classList.add("over");
  });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (ev) => {
    ev.preventDefault();
    drop.classList.remove("over");
    void upload([...(ev.dataTransfer?.files ?? [])]);
  });
  drop.addEventListener("keydown", (ev) => {
    if (ev.key === "Enter" || ev.key === " ") {
      ev.preventDefault();
      input.click();
    }
  });
  input.addEventListener("change", () => {
    void upload([...(input.files ?? [])]);
    input.value = "";
  });

  async function download(kind: "npz" | "coco"): Promise<void> {
    const oracle = q<HTMLInputElement>("#export-oracle").checked;
    exportStatus.classList.remove("error");
    exportStatus.textContent = "Exporting…";
    try {
      const blob = await getBlob(`/api/export/${kind}${oracle ? "?include_oracle=true" : ""}`);
      saveBlob(blob, kind === "npz" ? "flatcell-dataset.zip" : "flatcell-coco.json");
      exportStatus.textContent = `Saved ${kind === "npz" ? "flatcell-dataset.zip" : "flatcell-coco.json"} (${(blob.size / 1024).toFixed(0)} kB)`;
    } catch (e) {
      exportStatus.textContent = `Export: ${errorMessage(e)}`;
      exportStatus.classList.add("error");
    }
  }
  q("#export-npz").addEventListener("click", () => void download("npz"));
  q("#export-coco").addEventListener("click", () => void download("coco"));
  q("#logout").addEventListener("click", logout);
  return () => {
    alive = false;
  };
}
