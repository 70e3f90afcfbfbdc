// @vitest-environment jsdom
import { describe, expect, it } from "vitest";
import { backoffMs, isFatalStatus, openStream, parseMessage } from "./events";

describe("parseMessage", () => {
  it("parses the JSON data and keeps the event name", () => {
    expect(parseMessage({ event: "job", data: '{"id":3}' })).toEqual({ event: "job", data: { id: 3 } });
    expect(parseMessage({ event: "", data: "1" })).toEqual({ event: "message", data: 1 });
  });

  it("drops keep-alives and data that is not JSON", () => {
    expect(parseMessage({ event: "", data: "" })).toBeNull();
    expect(parseMessage({ event: "job", data: "{not json" })).toBeNull();
  });
});

describe("reconnecting", () => {
  it("backs off from one second, doubling, to at most fifteen", () => {
    expect([0, 1, 2, 3, 4, 5, 10].map(backoffMs)).toEqual([1000, 2000, 4000, 8000, 15000, 15000, 15000]);
  });

  it("gives up only on answers a retry cannot change", () => {
    expect(isFatalStatus(401)).toBe(true);
    expect(isFatalStatus(404)).toBe(true);
    expect(isFatalStatus(502)).toBe(false);
    expect(isFatalStatus(503)).toBe(false);
  });
});

function sse(chunks: string[]): Response {
  const body = new ReadableStream<Uint8Array>({
    start(c) {
      for (const ch of chunks) c.enqueue(new TextEncoder().encode(ch));
      c.close();
    },
  });
  return new Response(body, { headers: { "content-type": "text/event-stream" } });
}

describe("openStream", () => {
  it("sends the key, delivers events and reconnects when the server closes", async () => {
    localStorage.setItem("flatcell.key", "fc_test");
    const seen: unknown[] = [];
    const keys: (string | null)[] = [];
    let calls = 0;
    const fakeFetch = (async (_url: RequestInfo | URL, init?: RequestInit) => {
      calls++;
      keys.push(new Headers(init?.headers).get("X-API-Key"));
      return sse([`event: job\ndata: {"id":${calls}}\n\n`, ": keep-alive\n\n"]);
    }) as typeof fetch;
    let close = () => {};
    await new Promise<void>((done) => {
      close = openStream("/api/events", {
        fetch: fakeFetch,
        reconnectOnClose: () => true,
        onEvent: (event, data) => {
          seen.push([event, data]);
          if (seen.length === 2) done();
        },
      });
    });
    close();
    expect(seen).toEqual([
      ["job", { id: 1 }],
      ["job", { id: 2 }],
    ]);
    expect(keys).toEqual(["fc_test", "fc_test"]);
  }, 10000);

  it("stops on a 404 and says why", async () => {
    const fakeFetch = (async () =>
      new Response(JSON.stringify({ detail: "job 9 does not exist" }), { status: 404 })) as typeof fetch;
    const state = await new Promise<[string, string | undefined]>((done) => {
      openStream("/api/jobs/9/events", {
        fetch: fakeFetch,
        onEvent: () => {},
        onState: (s, detail) => s === "failed" && done([s, detail]),
      });
    });
    expect(state).toEqual(["failed", "job 9 does not exist"]);
  });
});
