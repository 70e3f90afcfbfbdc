// Server-sent events with the X-API-Key header (EventSource cannot send headers), reconnecting
// with a capped backoff. Errors that retrying cannot fix (401, 403, 404) stop the stream.
import { type EventSourceMessage, fetchEventSource } from "@microsoft/fetch-event-source";
import { errorText, getKey } from "./api";

export type StreamState = "connecting" | "open" | "retrying" | "closed" | "failed";

export interface StreamOptions {
  /** one parsed event (messages without data, such as keep-alives, are dropped) */
  onEvent: (event: string, data: unknown) => void;
  /** each time the stream (re)opens */
  onOpen?: () => void;
  onState?: (state: StreamState, detail?: string) => void;
  /** asked when the server ends the stream: true reconnects */
  reconnectOnClose?: () => boolean;
  fetch?: typeof fetch;
}

export interface ParsedEvent {
  event: string;
  data: unknown;
}

/** An SSE message as (event, JSON data); null for keep-alives and data that is not JSON. */
export function parseMessage(msg: Pick<EventSourceMessage, "event" | "data">): ParsedEvent | null {
  if (!msg.data) return null;
  try {
    return { event: msg.event || "message", data: JSON.parse(msg.data) };
  } catch {
    return null;
  }
}

/** Milliseconds before reconnect attempt `attempt` (0-based): 1 s doubling, at most 15 s. */
export function backoffMs(attempt: number): number {
  return Math.min(15000, 1000 * 2 ** Math.max(0, attempt));
}

/** Statuses after which another try would get the same answer. */
export function isFatalStatus(status: number): boolean {
  return status === 400 || status === 401 || status === 403 || status === 404 || status === 410;
}

class FatalError extends Error {}
class RetryError extends Error {}

/** Open a stream; the returned function closes it for good. */
export function openStream(path: string, opts: StreamOptions): () => void {
  const ctrl = new AbortController();
  const key = getKey();
  let attempt = 0;
  const state = (s: StreamState, detail?: string) => opts.onState?.(s, detail);
  state("connecting");
  fetchEventSource(path, {
    signal: ctrl.signal,
    headers: key ? { "X-API-Key": key } : {},
    openWhenHidden: true, // a supervisor's screen in the background stays live
    fetch: opts.fetch,
    async onopen(res) {
      if (!res.ok) {
        const text = await errorText(res);
        throw isFatalStatus(res.status) ? new FatalError(text) : new RetryError(text);
      }
      if (!res.headers.get("content-type")?.startsWith("text/event-stream")) {
        throw new FatalError(`${path} is not an event stream`);
      }
      attempt = 0;
      state("open");
      opts.onOpen?.();
    },
    onmessage(msg) {
      const ev = parseMessage(msg);
      if (ev) opts.onEvent(ev.event, ev.data);
    },
    onclose() {
      if (opts.reconnectOnClose?.()) throw new RetryError("the server closed the stream");
      state("closed");
    },
    onerror(err) {
      if (err instanceof FatalError) throw err;
      const wait = backoffMs(attempt++);
      state("retrying", err instanceof Error ? err.message : String(err));
      return wait;
    },
  }).catch((err: unknown) => {
    if (!ctrl.signal.aborted) state("failed", err instanceof Error ? err.message : String(err));
  });
  return () => ctrl.abort();
}
