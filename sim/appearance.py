"""How the simulated camera's picture varies, like real cells' do: seeded, named sets.

An :class:`Appearance` is everything about the picture that is not the cloth's shape: the
table's colour and texture, the fabric's colour and printed pattern, the key light's direction,
intensity and colour, and what the camera adds (exposure, sensor noise, blur, vignetting and a
few pixels of calibration error). It is drawn from a named set with a seed, and stored with
each image and trial (``as_dict``), so any picture can be rendered again.

Sets:

- ``clean``: the paper's picture, white cloth on a black table under the cell's two lights.
  Nothing is changed: the render is bit-identical to a cell without appearances.
- ``varied``: the training set, every factor drawn broadly (tables plain, grain or with tape
  markers; fabric plain, striped or checked, any colour).
- Held out (``HELD_OUT``), never allowed in a training job, each a scene with something no
  training draw has: ``wood-floor`` (a dark garment on a light wooden floor, warm light),
  ``green-markers`` (a pink cloth printed with a logo on a dark green table with yellow tape
  markers) and ``studio`` (a light grey table, a checked cloth in colours under a low side
  light, with strong noise, blur, vignetting and a 3-px calibration error).

The textures are made here with numpy and written into the compiled model's texture buffer
(``apply``), so changing the appearance between trials needs no recompilation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import mujoco
import numpy as np

from flatcell.appearances import APPEARANCE_SETS, CLEAN, HELD_OUT, TRAINING

__all__ = ["CLEAN", "HELD_OUT", "TRAINING", "Appearance", "draw"]

TABLE_TEXTURES = ("plain", "grain", "markers", "wood")
FABRIC_PATTERNS = ("plain", "stripes", "checks", "logo")
TABLE_TEX_PX = 256
FABRIC_TEX_PX = 128

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Appearance:
    set: str
    seed: int
    table_rgb: RGB = (0.015, 0.015, 0.015)
    table_texture: str = "plain"
    table_rgb2: RGB = (0.0, 0.0, 0.0)  # the texture's second colour (grain, markers, wood)
    fabric_rgb: RGB = (0.93, 0.93, 0.91)
    pattern: str = "plain"
    pattern_rgb: RGB = (0.2, 0.2, 0.6)
    pattern_period: float = 0.125  # the pattern's period as a fraction of the cloth's side
    light_dir: tuple[float, float, float] = (-0.6, 0.45, -0.66)
    light_diffuse: RGB = (0.5, 0.5, 0.5)
    ambient: float = 0.32
    exposure: float = 1.0  # gain on the linear image
    noise_sigma: float = 0.0  # sensor noise, grey levels
    blur_sigma_px: float = 0.0
    vignetting: float = 0.0  # the corners' loss of light, 0 to 1
    shift_px: tuple[float, float] = (0.0, 0.0)  # the calibration's error, image pixels
    textured: bool = field(default=False)  # needs the textured model (every set but clean)

    @property
    def clean(self) -> bool:
        return not self.textured

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("textured")
        return d

    # ---- the model ---------------------------------------------------------------------
    def apply(self, model: mujoco.MjModel) -> list[int]:
        """Write colours, textures and the key light into a textured model; returns the ids
        of the textures changed (a renderer must upload them again)."""
        model.light_dir[model.light("key").id] = np.asarray(self.light_dir) / np.linalg.norm(
            self.light_dir)
        model.light_diffuse[model.light("key").id] = self.light_diffuse
        model.vis.headlight.ambient[:] = self.ambient
        changed = []
        for name, pixels in (("table_tex", self.table_pixels()),
                             ("cloth_tex", self.fabric_pixels())):
            tid = model.texture(name).id
            adr, w, h = model.tex_adr[tid], model.tex_width[tid], model.tex_height[tid]
            model.tex_data[adr:adr + w * h * 3] = pixels.reshape(-1)
            changed.append(tid)
        return changed

    def table_pixels(self) -> np.ndarray:
        n = TABLE_TEX_PX
        rng = np.random.default_rng([self.seed, 1])
        c1, c2 = np.array(self.table_rgb), np.array(self.table_rgb2)
        yy, xx = np.mgrid[0:n, 0:n] / n
        if self.table_texture == "grain":  # fine noise, like felt or a painted board
            t = cv2.GaussianBlur(rng.random((n, n)).astype(np.float32), (0, 0), 1.2)
            t = (t - t.min()) / max(float(np.ptp(t)), 1e-6)
        elif self.table_texture == "wood":  # planks with rings along them
            phase = rng.uniform(0, 6.3)
            warp = 0.8 * np.sin(2 * np.pi * yy * 1.5 + phase)
            rings = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * 9 + warp + 0.3 * np.sin(yy * 17)))
            planks = (np.floor(xx * 4) % 2) * 0.25
            t = np.clip(0.75 * rings ** 3 + planks, 0, 1)
        elif self.table_texture == "markers":  # tape squares scattered over a plain table
            t = np.zeros((n, n))
            for _ in range(int(rng.integers(4, 9))):
                x0, y0 = rng.integers(0, n - 12, size=2)
                s = int(rng.integers(5, 11))
                t[y0:y0 + s, x0:x0 + s] = 1.0
        else:
            t = np.zeros((n, n))
        img = c1[None, None] * (1 - t[..., None]) + c2[None, None] * t[..., None]
        return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)

    def fabric_pixels(self) -> np.ndarray:
        n = FABRIC_TEX_PX
        c1, c2 = np.array(self.fabric_rgb), np.array(self.pattern_rgb)
        yy, xx = (np.mgrid[0:n, 0:n] + 0.5) / n
        k = 1.0 / self.pattern_period
        if self.pattern == "stripes":
            t = ((xx * k) % 1.0 < 0.35).astype(float)
        elif self.pattern == "checks":
            t = (((np.floor(xx * k) + np.floor(yy * k)) % 2) == 1).astype(float)
        elif self.pattern == "logo":  # a ring and a bar in the middle, like a printed brand
            r = np.hypot(xx - 0.5, yy - 0.45)
            t = (((r > 0.12) & (r < 0.19)) | ((abs(xx - 0.5) < 0.2) & (abs(yy - 0.72) < 0.04))
                 ).astype(float)
        else:
            t = np.zeros((n, n))
        img = c1[None, None] * (1 - t[..., None]) + c2[None, None] * t[..., None]
        return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)

    # ---- the camera --------------------------------------------------------------------
    def develop(self, image: np.ndarray, frame: int) -> np.ndarray:
        """What the camera adds to the rendered light: exposure, vignetting, blur, the
        calibration's error, then sensor noise (drawn per frame from the seed)."""
        if self.clean:
            return image
        out = image.astype(np.float32) * self.exposure
        h, w = out.shape[:2]
        if self.vignetting > 0:
            yy, xx = np.mgrid[0:h, 0:w]
            r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
            out *= (1.0 - self.vignetting * r2)[..., None]
        if self.blur_sigma_px > 0:
            out = np.asarray(cv2.GaussianBlur(out, (0, 0), self.blur_sigma_px), np.float32)
        if any(self.shift_px):
            m = np.array([[1, 0, self.shift_px[0]], [0, 1, self.shift_px[1]]], np.float32)
            out = np.asarray(cv2.warpAffine(out, m, (w, h), borderMode=cv2.BORDER_REPLICATE),
                             np.float32)
        if self.noise_sigma > 0:
            rng = np.random.default_rng([self.seed, 2, frame])
            out += rng.normal(0.0, self.noise_sigma, size=out.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)


# ---- the sets ----------------------------------------------------------------------------
def _rgb(rng: np.random.Generator, lo: float, hi: float, sat: float = 1.0) -> RGB:
    """A colour of value in [lo, hi] and saturation at most ``sat``."""
    v = rng.uniform(lo, hi)
    s = rng.uniform(0, sat)
    hue = rng.uniform(0, 1)
    hsv = np.array([[[hue * 360, s, v]]], np.float32)
    r, g, b = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]
    return (float(r), float(g), float(b))


def _light(rng: np.random.Generator, *, low: bool = False) -> dict[str, Any]:
    az = rng.uniform(0, 2 * np.pi)
    el = rng.uniform(0.35, 0.7) if low else rng.uniform(0.6, 1.4)
    i = rng.uniform(0.35, 0.65)
    tint = rng.uniform(-0.08, 0.08, size=3)
    return {"light_dir": (float(-np.cos(az) * np.cos(el)), float(-np.sin(az) * np.cos(el)),
                          float(-np.sin(el))),
            "light_diffuse": tuple(float(np.clip(i * (1 + t), 0, 1)) for t in tint),
            "ambient": float(rng.uniform(0.22, 0.4))}


def _camera(rng: np.random.Generator, *, strong: bool = False) -> dict[str, Any]:
    k = 2.0 if strong else 1.0
    return {"exposure": float(rng.uniform(0.8, 1.25)),
            "noise_sigma": float(rng.uniform(0, 4) * k),
            "blur_sigma_px": float(rng.uniform(0, 0.6) * k),
            "vignetting": float(rng.uniform(0, 0.25) * k),
            "shift_px": (3.0, -2.0) if strong else tuple(float(v) for v in rng.uniform(-2, 2, 2))}


def _varied(rng: np.random.Generator) -> dict[str, Any]:
    texture = str(rng.choice(["plain", "grain", "markers"]))
    dark_table = rng.random() < 0.5
    table = _rgb(rng, 0.02, 0.3, 0.6) if dark_table else _rgb(rng, 0.45, 0.85, 0.5)
    # the fabric differs from the table: light on dark, dark or coloured on light
    fabric = _rgb(rng, 0.55, 0.98, 0.8) if dark_table else _rgb(rng, 0.05, 0.35, 0.8)
    pattern = str(rng.choice(["plain", "plain", "stripes", "checks"]))
    return {"table_rgb": table, "table_texture": texture,
            "table_rgb2": _rgb(rng, 0.1, 0.9, 0.9), "fabric_rgb": fabric, "pattern": pattern,
            "pattern_rgb": _rgb(rng, 0.2, 0.9, 0.9), "pattern_period": float(rng.uniform(0.08,
                                                                                          0.25)),
            **_light(rng), **_camera(rng)}


def _wood_floor(rng: np.random.Generator) -> dict[str, Any]:
    return {"table_rgb": (0.78, 0.6, 0.4), "table_texture": "wood",
            "table_rgb2": (0.55, 0.36, 0.2), "fabric_rgb": _rgb(rng, 0.08, 0.2, 0.6),
            "pattern": "plain", **_light(rng),
            "light_diffuse": (0.62, 0.52, 0.4), **_camera(rng)}


def _green_markers(rng: np.random.Generator) -> dict[str, Any]:
    return {"table_rgb": (0.05, 0.22, 0.1), "table_texture": "markers",
            "table_rgb2": (0.95, 0.85, 0.1), "fabric_rgb": (0.95, 0.62, 0.72),
            "pattern": "logo", "pattern_rgb": (0.35, 0.1, 0.45), **_light(rng),
            "light_diffuse": (0.42, 0.48, 0.55), **_camera(rng)}


def _studio(rng: np.random.Generator) -> dict[str, Any]:
    return {"table_rgb": (0.72, 0.72, 0.74), "table_texture": "grain",
            "table_rgb2": (0.62, 0.62, 0.64), "fabric_rgb": _rgb(rng, 0.05, 0.3, 0.9),
            "pattern": "checks", "pattern_rgb": _rgb(rng, 0.5, 0.95, 0.9),
            "pattern_period": float(rng.uniform(0.1, 0.2)), **_light(rng, low=True),
            **_camera(rng, strong=True)}


SETS: dict[str, Callable[[np.random.Generator], dict[str, Any]] | None] = {
    CLEAN: None, TRAINING: _varied, "wood-floor": _wood_floor, "green-markers": _green_markers,
    "studio": _studio,
}


def draw(name: str, seed: int) -> Appearance:
    """The appearance of set ``name`` for a seed (a trial's or an image's)."""
    if name not in SETS:
        raise ValueError(f"unknown appearance set {name!r}; choose from {sorted(SETS)}")
    sampler = SETS[name]
    if sampler is None:  # nothing varies: one clean appearance, whatever the seed
        return Appearance(set=name, seed=0)
    rng = np.random.default_rng([seed, 0x0A77])
    return Appearance(set=name, seed=seed, textured=True, **sampler(rng))

assert set(SETS) == set(APPEARANCE_SETS), "flatcell/appearances.py names every set"
