// Entry: a login form for the API key, then the annotate page.
import "./style.css";
import { ApiError, getJson, getKey, setKey } from "./api";
import { escapeHtml, mountAnnotate } from "./annotate";
import type { Me } from "./types";

const root = document.querySelector<HTMLElement>("#app")!;

function showLogin(message = ""): void {
  root.innerHTML = `
    <form id="login" class="login">
      <h1>flatcell</h1>
      <p>Dual-arm fabric flattening: label where the two arms should press.</p>
      <label>API key <input id="key" name="key" type="password" autocomplete="off" required /></label>
      <button type="submit">Log in</button>
      <p id="login-error" class="error">${escapeHtml(message)}</p>
    </form>`;
  const form = root.querySelector<HTMLFormElement>("#login")!;
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const key = root.querySelector<HTMLInputElement>("#key")!.value.trim();
    try {
      const me = await getJson<Me>("/api/auth/me", key);
      setKey(key);
      start(me);
    } catch (e) {
      showLogin(e instanceof ApiError ? e.message : String(e));
    }
  });
  root.querySelector<HTMLInputElement>("#key")!.focus();
}

function logout(): void {
  setKey(null);
  showLogin();
}

function start(me: Me): void {
  if (me.role === "client") {
    showLogin("Client keys are for the REST API; log in with a demonstrator or supervisor key.");
    return;
  }
  mountAnnotate(root, me, logout);
}

async function boot(): Promise<void> {
  if (!getKey()) return showLogin();
  try {
    start(await getJson<Me>("/api/auth/me"));
  } catch (e) {
    setKey(null);
    showLogin(e instanceof ApiError ? e.message : String(e));
  }
}

void boot();
