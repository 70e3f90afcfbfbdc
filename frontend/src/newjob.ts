// The dashboard's "New job" panel: a kind, then the form its params schema generates
// (jobform.ts); the server's 422 shows under the form, the fields it names marked.
import { ApiError, getJson, postJson } from "./api";
import { errorMessage, esc } from "./html";
import {
  docHtml, type FieldSpec, fieldsOf, FormError, initialText, limitText, readValues, refusedFields,
} from "./jobform";
import type { JobKind, JobPublic, ListOf, PolicyPublic } from "./types";

function fieldHtml(f: FieldSpec, path: string, policies: string[]): string {
  const id = `jf-${path.replace(/\./g, "-")}`;
  const hint = [esc(limitText(f)), docHtml(f.description)].filter(Boolean).join(" · ");
  const label = `<span class="jf-name">${esc(f.name)}${f.required ? " *" : ""}</span>`;
  const hintHtml = hint ? `<small class="jf-hint">${hint}</small>` : "";
  const attrs = `id="${id}" name="${esc(path)}" data-path="${esc(path)}"`;
  const group = (options: string[], chosen: unknown) => {
    const on = new Set(Array.isArray(chosen) ? chosen.map(String) : []);
    return options.map((o) => `<label class="jf-check"><input type="checkbox" data-group="${esc(path)}" value="${esc(o)}"${on.has(o) ? " checked" : ""} /> ${esc(o)}</label>`).join("");
  };
  switch (f.kind) {
    case "integer":
    case "number": {
      const step = f.kind === "integer" ? "1" : "any";
      const lim = `${f.min !== undefined ? ` min="${f.min}"` : ""}${f.max !== undefined ? ` max="${f.max}"` : ""}`;
      return `<label class="jf-field">${label}<input ${attrs} type="number" step="${step}"${lim} value="${esc(initialText(f))}" />${hintHtml}</label>`;
    }
    case "choice":
    case "policy": {
      const options = f.kind === "choice" ? (f.options ?? []) : policies;
      const d = initialText(f);
      const blank = f.nullable || !d ? `<option value=""${d ? "" : " selected"}>${f.nullable ? "none" : "choose…"}</option>` : "";
      const opts = options.map((o) => `<option value="${esc(o)}"${o === d ? " selected" : ""}>${esc(o)}</option>`).join("");
      return `<label class="jf-field">${label}<select ${attrs}>${blank}${opts}</select>${hintHtml}</label>`;
    }
    case "boolean":
      return `<label class="jf-field jf-bool"><input ${attrs} type="checkbox"${f.default === true ? " checked" : ""} />${label}${hintHtml}</label>`;
    case "choices":
    case "policies":
      return `<fieldset class="jf-field jf-group" ${attrs}><legend>${label}</legend>${group(f.kind === "choices" ? (f.options ?? []) : policies, f.default)}${hintHtml}</fieldset>`;
    case "object": {
      const include = f.nullable
        ? `<label class="jf-check"><input type="checkbox" data-path="${esc(path)}.$include" class="jf-include" /> include</label>`
        : "";
      const inner = (f.fields ?? []).map((c) => fieldHtml(c, `${path}.${c.name}`, policies)).join("");
      return `<fieldset class="jf-field jf-object" ${attrs}><legend>${label}</legend>${include}<div class="jf-inner"${f.nullable ? " hidden" : ""}>${inner}</div>${hintHtml}</fieldset>`;
    }
    case "texts":
    case "numbers":
    case "text":
    case "json":
      return `<label class="jf-field">${label}<input ${attrs} type="text" value="${esc(initialText(f))}" />${hintHtml}</label>`;
  }
}

/** Policy names as job params spell them: built-ins by name, learned as learned/NAME@VERSION. */
export function policyNames(policies: PolicyPublic[]): string[] {
  return policies.map((p) => p.name);
}

export class NewJob {
  private kinds: JobKind[] = [];
  private policies: string[] = [];
  private fields: FieldSpec[] = [];
  private readonly el: { kind: HTMLSelectElement; form: HTMLFormElement; fields: HTMLElement; error: HTMLElement; desc: HTMLElement; submit: HTMLButtonElement };

  constructor(
    section: HTMLElement,
    private readonly onCreated: (job: JobPublic) => void,
  ) {
    section.innerHTML = `
      <details id="new-job-box">
        <summary><h2>New job</h2></summary>
        <form id="new-job" novalidate>
          <label class="jf-field">kind <select id="new-job-kind"></select></label>
          <p id="new-job-desc" class="muted"></p>
          <div id="new-job-fields" class="jf-fields"></div>
          <p id="new-job-error" class="error" role="alert"></p>
          <button id="new-job-submit" type="submit">Start job</button>
        </form>
      </details>`;
    const q = <T extends HTMLElement>(s: string) => section.querySelector<T>(s)!;
    this.el = {
      kind: q<HTMLSelectElement>("#new-job-kind"), form: q<HTMLFormElement>("#new-job"), fields: q("#new-job-fields"),
      error: q("#new-job-error"), desc: q("#new-job-desc"), submit: q<HTMLButtonElement>("#new-job-submit"),
    };
    this.el.kind.addEventListener("change", () => this.showKind());
    this.el.fields.addEventListener("change", (ev) => {
      const t = ev.target as HTMLInputElement;
      if (t.classList.contains("jf-include")) {
        t.closest("fieldset")!.querySelector<HTMLElement>(".jf-inner")!.hidden = !t.checked;
      }
      t.closest(".jf-field")?.classList.remove("invalid");
    });
    this.el.form.addEventListener("submit", (ev) => {
      ev.preventDefault();
      void this.submit();
    });
  }

  async load(): Promise<void> {
    try {
      const [kinds, policies] = await Promise.all([
        getJson<ListOf<JobKind>>("/api/job-kinds"),
        getJson<ListOf<PolicyPublic>>("/api/policies"),
      ]);
      this.kinds = kinds.data.filter((k) => !k.internal);
      this.policies = policyNames(policies.data);
      const current = this.el.kind.value;
      this.el.kind.innerHTML = this.kinds.map((k) => `<option value="${esc(k.kind)}">${esc(k.kind)}</option>`).join("");
      if (this.kinds.some((k) => k.kind === current)) this.el.kind.value = current;
      this.showKind();
    } catch (e) {
      this.el.error.textContent = `Job kinds: ${errorMessage(e)}`;
    }
  }

  private showKind(): void {
    const kind = this.kinds.find((k) => k.kind === this.el.kind.value);
    this.fields = kind ? fieldsOf(kind.params_schema) : [];
    this.el.desc.innerHTML = docHtml(kind?.description ?? "");
    this.el.fields.innerHTML = this.fields.map((f) => fieldHtml(f, f.name, this.policies)).join("");
    this.el.error.textContent = "";
  }

  private reader() {
    const box = this.el.fields;
    const at = (path: string) => box.querySelector<HTMLInputElement>(`[data-path="${CSS.escape(path)}"]`);
    return {
      text: (path: string) => at(path)?.value ?? "",
      checked: (path: string) => at(path)?.checked ?? false,
      all: (path: string) =>
        [...box.querySelectorAll<HTMLInputElement>(`input[data-group="${CSS.escape(path)}"]:checked`)].map((i) => i.value),
    };
  }

  private async submit(): Promise<void> {
    const kind = this.el.kind.value;
    for (const el of this.el.fields.querySelectorAll(".invalid")) el.classList.remove("invalid");
    this.el.error.textContent = "";
    let params: Record<string, unknown>;
    try {
      params = readValues(this.fields, this.reader());
    } catch (e) {
      this.el.error.textContent = e instanceof FormError ? e.message : errorMessage(e);
      return;
    }
    this.el.submit.disabled = true;
    try {
      const job = await postJson<JobPublic>("/api/jobs", { kind, params });
      this.onCreated(job);
    } catch (e) {
      const msg = errorMessage(e);
      this.el.error.textContent = msg;
      if (e instanceof ApiError && e.status >= 400 && e.status < 500) {
        for (const p of refusedFields(msg, this.fields, params)) {
          this.el.fields.querySelector(`[data-path="${CSS.escape(p)}"]`)?.closest(".jf-field")?.classList.add("invalid");
        }
      }
    } finally {
      this.el.submit.disabled = false;
    }
  }
}
