"""Running `flatcell bench NAME --json --quick` as a user does, for the bench tests."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.helpers import share_sim_library

# As a user runs them outside `make` (which exports MUJOCO_GL): the simulator's benches pick
# a headless backend themselves (sim/__init__.py).
NO_GL_ENV = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}


def bench_json(name: str, data_dir: Path | None = None, **settings: str) -> dict:
    """The bench's figures, run with this process's environment as it is now, but MUJOCO_GL;
    ``data_dir``: on that data dir (its own database, the run's simulator state library);
    ``settings``: more variables."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | settings
    if data_dir is not None:
        env["FLATCELL_DATA_DIR"] = str(data_dir)
        env.pop("FLATCELL_DATABASE_URL", None)
        share_sim_library(data_dir)
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", name, "--json",
                           "--quick"], capture_output=True, text=True, timeout=800, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)
