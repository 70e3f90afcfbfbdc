import { defineConfig } from "vitest/config";

export default defineConfig({
  build: { outDir: "dist", emptyOutDir: true },
  server: { proxy: { "/api": "http://127.0.0.1:8000" } },
  // Node by default: a test file that needs a DOM says so with a `@vitest-environment jsdom`
  // docblock (jsdom costs about a second a file).
  test: { environment: "node", globals: true },
});
