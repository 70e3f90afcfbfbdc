"""docs/learned-il1.png: held-out simulated starts with the shipped policy's points and PN map.

`MUJOCO_GL=egl python docs/learned_figure.py` (seeds 60000–60003: used by no labelling job).
Each row: the start with the chosen pair (left green, right red), the PN map over the image, and
the cloth after that one operation with its coverage.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from flatcell.perception import perceive
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED
from flatcell.vision.maps import draw_points
from sim.cell import SimCell

OUT = Path(__file__).with_name("learned-il1.png")


def label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def main() -> None:
    policy = LearnedPolicy(SHIPPED[0].path, avoid_repeats=False)
    cell = SimCell("I")
    rows = []
    for seed in range(60_000, 60_004):
        obs = cell.reset(seed)
        seen = perceive(obs.image, full_area_px=cell.full_area_px)
        action = policy.act(seen, np.random.default_rng(seed))
        assert policy.last_map is not None
        heat = (255 * policy.last_map / max(float(policy.last_map.max()), 1e-6)).astype(np.uint8)
        heat = cv2.cvtColor(cv2.applyColorMap(heat, cv2.COLORMAP_INFERNO), cv2.COLOR_BGR2RGB)
        cell.execute(action)
        after = cell.observe().image
        cov = perceive(after, full_area_px=cell.full_area_px).coverage
        rows.append(np.hstack([
            label(draw_points(obs.image, [action.left], [action.right], radius_px=4),
                  f"seed {seed}: {seen.coverage:.2f}"),
            label(heat, "PN map"), label(after, f"after one operation: {cov:.2f}")]))
    cell.close()
    cv2.imwrite(str(OUT), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    print(OUT)


if __name__ == "__main__":
    main()
