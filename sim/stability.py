"""When the cloth simulation has blown up: NaN, runaway vertices, or MuJoCo's own reset."""

from __future__ import annotations

import mujoco
import numpy as np

from flatcell.cell import CellUnstable

_BAD = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC)


def check_stable(data: mujoco.MjData, vert_dadr: np.ndarray, max_speed_m_s: float) -> None:
    """Raise CellUnstable if the cloth state is not finite or a vertex moves too fast."""
    qv = data.qvel[vert_dadr[:, None] + np.arange(3)]
    if not (np.isfinite(data.qpos).all() and np.isfinite(qv).all()):
        raise CellUnstable(f"NaN in the cloth state at t={data.time:.3f} s")
    speed = float(np.linalg.norm(qv, axis=1).max())
    if speed > max_speed_m_s:
        raise CellUnstable(f"cloth vertex at {speed:.1f} m/s at t={data.time:.3f} s")
    for kind in _BAD:
        if data.warning[kind].number > 0:
            # MuJoCo has already reset the data; what it found is in the warning's name.
            raise CellUnstable(f"MuJoCo found NaN or huge values ({kind.name}) and reset the "
                               f"simulation")
