// A small client for the flatcell API: the key goes in X-API-Key, errors carry the server's text.

const KEY = "flatcell.key";

export class ApiError extends Error {
  constructor(
    public status: number,
    message: string,
  ) {
    super(message);
  }
}

export function getKey(): string | null {
  return localStorage.getItem(KEY);
}

export function setKey(key: string | null): void {
  if (key) localStorage.setItem(KEY, key);
  else localStorage.removeItem(KEY);
}

export async function errorText(res: Response): Promise<string> {
  try {
    const body = await res.json();
    if (typeof body.detail === "string") return body.detail;
    return JSON.stringify(body.detail ?? body);
  } catch {
    return `${res.status} ${res.statusText}`;
  }
}

async function call(path: string, init: RequestInit = {}, key = getKey()): Promise<Response> {
  const headers = new Headers(init.headers);
  if (key) headers.set("X-API-Key", key);
  if (init.body && typeof init.body === "string") headers.set("Content-Type", "application/json");
  const res = await fetch(path, { ...init, headers });
  if (!res.ok) throw new ApiError(res.status, await errorText(res));
  return res;
}

export async function getJson<T>(path: string, key?: string): Promise<T> {
  return (await call(path, {}, key ?? getKey())).json() as Promise<T>;
}

export async function postJson<T>(path: string, body: unknown = {}): Promise<T> {
  return (await call(path, { method: "POST", body: JSON.stringify(body) })).json() as Promise<T>;
}

/** POST a multipart form (file uploads); the browser sets its Content-Type and boundary. */
export async function postForm<T>(path: string, form: FormData): Promise<T> {
  return (await call(path, { method: "POST", body: form })).json() as Promise<T>;
}

/** A response's body as a Blob (downloads). */
export async function getBlob(path: string): Promise<Blob> {
  return (await call(path)).blob();
}

/** A request whose answer has no body worth reading (204 and the like). */
export async function send(method: string, path: string, body?: unknown): Promise<void> {
  await call(path, body === undefined ? { method } : { method, body: JSON.stringify(body) });
}

/** Fetch an image with the key and decode it, so it is ready to draw without a wait. */
export async function loadImage(path: string): Promise<HTMLImageElement> {
  const blob = await (await call(path)).blob();
  const img = new Image();
  img.src = URL.createObjectURL(blob);
  await img.decode();
  return img;
}
