"""Running `flatcell bench NAME --json --quick` as a user does, for the bench tests."""

from __future__ import annotations

import json
import os
import subprocess
import sys

# As a user runs them outside `make` (which exports MUJOCO_GL): the simulator's benches pick
# a headless backend themselves (sim/__init__.py).
NO_GL_ENV = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}


def bench_json(name: str) -> dict:
    """The bench's figures, run with this process's environment as it is now, but MUJOCO_GL."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", name, "--json",
                           "--quick"], capture_output=True, text=True, timeout=800, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)
