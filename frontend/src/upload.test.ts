// @vitest-environment jsdom
import { describe, expect, it } from "vitest";
import { ApiError } from "./api";
import type { ListOf, UploadedImage } from "./types";
import { pool, resultOf, resultText, tally } from "./upload";

function answer(id: number, created: boolean): ListOf<UploadedImage> {
  return {
    data: [{
      id, created, sha256: "x", source: "upload", original_name: "a.png", coverage: 0.5, png_url: `/api/images/${id}/png`,
      width: 256, height: 256, mask_area_px: 100, full_area_px: 200, centroid_x: 128, centroid_y: 128,
      created_at: "2025-01-01T00:00:00+00:00",
    }],
    count: 1,
  };
}

describe("upload results", () => {
  it("tells added, already there and refused apart, with the server's reason", () => {
    const added = resultOf("a.png", answer(12, true));
    const dup = resultOf("b.png", answer(7, false));
    const bad = resultOf("notes.txt", new ApiError(422, "notes.txt: not a PNG, JPEG or BMP image"));
    const lost = resultOf("c.png", new TypeError("Failed to fetch"));
    expect([added.outcome, dup.outcome, bad.outcome, lost.outcome]).toEqual(["added", "duplicate", "refused", "refused"]);
    expect(resultText(added)).toBe("added as image 12");
    expect(resultText(dup)).toBe("already there (image 7)");
    expect(resultText(bad)).toBe("refused: not a PNG, JPEG or BMP image"); // its line names the file
    const quoted = resultOf("odd name.png", new ApiError(422, "'odd name.png': the fabric region gives no left candidates"));
    expect(resultText(quoted)).toBe("refused: the fabric region gives no left candidates");
    expect(resultText(resultOf("x.png", new ApiError(413, "x.png is over 20 MB")))).toBe("refused: x.png is over 20 MB");
    expect(resultText(lost)).toBe("refused: not sent: Failed to fetch");
    expect(tally([added, dup, bad, lost])).toEqual({ added: 1, duplicate: 1, refused: 2 });
  });

  it("runs at most `limit` uploads at once and keeps the files' order", async () => {
    let running = 0;
    let peak = 0;
    const done: number[] = [];
    const out = await pool([30, 10, 20, 5, 1], 2, async (ms) => {
      running++;
      peak = Math.max(peak, running);
      await new Promise((r) => setTimeout(r, ms));
      running--;
      return ms * 2;
    }, (_r, i) => done.push(i));
    expect(out).toEqual([60, 20, 40, 10, 2]);
    expect(peak).toBe(2);
    expect(done.sort()).toEqual([0, 1, 2, 3, 4]);
    expect(await pool([], 2, async (x: number) => x)).toEqual([]);
  });
});
