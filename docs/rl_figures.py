"""Figure 11 of the paper from the stored metrics: the dashboard's training curves of the shipped
RL rounds, photographed in headless Chromium on a throwaway database:

    MUJOCO_GL=egl .venv/bin/python docs/rl_figures.py

`flatcell bootstrap` registers `learned/rl@1` and `learned/rl@2` with the curves their
checkpoints carry; the dashboard draws them (critic: loss, mean Q, batch reward per iteration;
actor; held-out rank correlation per epoch). Writes docs/rl-curves-1.png and docs/rl-curves-2.png.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.e2e.browser import chromium  # noqa: E402

PORT = 8670
BASE = f"http://127.0.0.1:{PORT}"


def main() -> None:
    data = Path(tempfile.mkdtemp(prefix="flatcell-rl-figures-"))
    env = {**os.environ, "FLATCELL_DATA_DIR": str(data), "MUJOCO_GL": "egl"}
    cli = [sys.executable, "-m", "cli"]
    subprocess.run([*cli, "db", "upgrade"], env=env, check=True, capture_output=True)
    subprocess.run([*cli, "bootstrap", "--generate", "0"], env=env, check=True,
                   capture_output=True)
    keys = dict(line.split() for line in (data / "starter-keys.txt").read_text().splitlines())
    server = subprocess.Popen([*cli, "serve", "--port", str(PORT)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(120):
            try:
                if httpx.get(f"{BASE}/api/health").status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.5)
        with chromium() as browser:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.goto(BASE)
            page.fill("#key", keys["supervisor"])
            page.press("#key", "Enter")
            page.locator("#curve-policy").wait_for(timeout=60_000)
            for version in (1, 2):
                page.select_option("#curve-policy", f"learned/rl@{version}")
                page.locator(f'#curve-charts[data-policy="learned/rl@{version}"]'
                             f'[data-loaded="1"]').wait_for(timeout=60_000)
                page.wait_for_timeout(1500)  # the charts' animation
                section = page.locator("#curve-charts").locator("..")
                section.screenshot(path=str(ROOT / "docs" / f"rl-curves-{version}.png"))
    finally:
        server.terminate()
        server.wait(timeout=30)


if __name__ == "__main__":
    main()
