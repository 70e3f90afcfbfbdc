// The keys page (admins): create a key for a name and role (shown once), list every key with
// its last use, revoke one (a second click confirms).
import { getJson, postJson, send } from "./api";
import { errorMessage, esc, headerHtml, when } from "./html";
import { navHtml } from "./routes";
import type { KeyCreated, KeyPublic, ListOf, Me } from "./types";

const ROLES = ["demonstrator", "supervisor", "client", "admin"];

/**
 * The warning for a key made for a name that has live keys already: a second key of the same
 * person (their labels count together), which is right when it replaces the old one and wrong
 * when two people were given one name. Null for a new name.
 */
export function secondKeyWarning(name: string, others: readonly string[]): string | null {
  if (!others.length) return null;
  const list = others.map((p) => `fc_${p}_…`).join(", ");
  return `${name} already has ${others.length === 1 ? "a live key" : `${others.length} live keys`} (${list}): this is one more key for the same person, and their labels count together. If it replaces the old key, revoke that one below; if it is for someone else, revoke this one and use a name of their own.`;
}

/** A key's state in the list: revoked, never used, or in use. */
export function keyState(k: Pick<KeyPublic, "revoked_at" | "last_used_at">): "revoked" | "unused" | "live" {
  return k.revoked_at ? "revoked" : k.last_used_at ? "live" : "unused";
}

export function keyRow(k: KeyPublic): string {
  const state = keyState(k);
  return `<tr data-prefix="${esc(k.prefix)}" data-state="${state}">
    <td class="prefix"><code>fc_${esc(k.prefix)}_…</code></td><td class="name">${esc(k.annotator.name)}</td>
    <td class="role">${esc(k.annotator.role)}</td><td class="created">${esc(when(k.created_at))}</td>
    <td class="last-used">${k.last_used_at ? esc(when(k.last_used_at)) : "never"}</td>
    <td class="revoked">${k.revoked_at ? esc(when(k.revoked_at)) : ""}
      ${state === "revoked" ? "" : `<button type="button" class="revoke">Revoke</button>`}</td></tr>`;
}

export function mountKeys(root: HTMLElement, me: Me, logout: () => void): () => void {
  root.innerHTML = `
    ${headerHtml(me, "keys", navHtml(me.role, "keys"))}
    <main class="keyspage">
      <section class="panel">
        <h2>New key</h2>
        <form id="new-key" class="filters">
          <label>Name <input id="key-name" type="text" maxlength="64" required /></label>
          <label>Role <select id="key-role">${ROLES.map((r) => `<option>${r}</option>`).join("")}</select></label>
          <button id="key-create" type="submit">Create key</button>
        </form>
        <p id="key-error" class="error" role="alert"></p>
        <div id="key-once" class="key-once" hidden>
          <p>The key for <strong id="key-once-name"></strong>: copy it now, it is shown only once.</p>
          <p id="key-warning" class="warning" role="alert" hidden></p>
          <input id="key-once-value" type="text" readonly />
          <button id="key-copy" type="button">Copy</button>
          <button id="key-done" type="button">Done</button>
        </div>
      </section>
      <section class="panel">
        <h2>Keys</h2>
        <p id="keys-status" class="muted"></p>
        <div class="table-wrap">
          <table id="keys">
            <thead><tr><th>Key</th><th>Name</th><th>Role</th><th>Created</th><th>Last used</th><th>Revoked</th></tr></thead>
            <tbody></tbody>
          </table>
        </div>
      </section>
    </main>`;
  const q = <T extends HTMLElement>(s: string) => root.querySelector<T>(s)!;
  const tbody = q("#keys tbody");
  const status = q("#keys-status");
  const once = q("#key-once");
  const onceValue = q<HTMLInputElement>("#key-once-value");

  async function load(): Promise<void> {
    try {
      const res = await getJson<ListOf<KeyPublic>>("/api/admin/keys");
      tbody.innerHTML = res.data.map(keyRow).join("");
      const live = res.data.filter((k) => !k.revoked_at).length;
      status.textContent = `${res.count} keys, ${live} not revoked · last use is recorded to the minute`;
    } catch (e) {
      status.textContent = errorMessage(e);
      status.classList.add("error");
    }
  }

  q<HTMLFormElement>("#new-key").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const error = q("#key-error");
    error.textContent = "";
    try {
      const made = await postJson<KeyCreated>("/api/admin/keys", {
        name: q<HTMLInputElement>("#key-name").value, role: q<HTMLSelectElement>("#key-role").value,
      });
      q("#key-once-name").textContent = `${made.annotator.name} (${made.annotator.role})`;
      const warning = secondKeyWarning(made.annotator.name, made.other_live_keys ?? []);
      q("#key-warning").textContent = warning ?? "";
      q("#key-warning").hidden = warning === null;
      onceValue.value = made.key;
      once.hidden = false;
      onceValue.select();
      q<HTMLInputElement>("#key-name").value = "";
      await load();
    } catch (e) {
      error.textContent = errorMessage(e);
    }
  });
  q("#key-copy").addEventListener("click", () => {
    onceValue.select();
    void navigator.clipboard?.writeText(onceValue.value).catch(() => undefined);
  });
  q("#key-done").addEventListener("click", () => {
    onceValue.value = ""; // gone from the page: it cannot be shown again
    once.hidden = true;
  });
  tbody.addEventListener("click", async (ev) => {
    const b = (ev.target as HTMLElement).closest<HTMLButtonElement>("button.revoke");
    if (!b) return;
    if (b.dataset.confirm !== "1") {
      b.dataset.confirm = "1";
      b.textContent = "Really revoke?";
      return;
    }
    const prefix = b.closest<HTMLElement>("tr")!.dataset.prefix!;
    b.disabled = true;
    try {
      await send("POST", `/api/admin/keys/${encodeURIComponent(prefix)}/revoke`);
      await load();
    } catch (e) {
      status.textContent = `Revoke ${prefix}: ${errorMessage(e)}`;
      status.classList.add("error");
      b.disabled = false;
    }
  });
  q("#logout").addEventListener("click", logout);
  void load();
  return () => {
    onceValue.value = "";
  };
}
