"""RealCell: a camera over the table, two arms behind `flatcell.control.DualArm`, and the
calibration `flatcell calibrate` wrote.

It runs the same press-and-pull controller as the simulated cell. What it cannot do, it does
not claim: no snapshots (a takeover resumes from what the camera sees), no fault drills, no
oracle, no 3-D frames. A reset is the cloth the operator laid down: the seed, fabric and tier
are the operator's labels for it, recorded with the trial.
"""

from __future__ import annotations

import importlib
import json
import socket
from collections.abc import Callable
from typing import Protocol

import numpy as np

from flatcell.calibration import Calibration, OffTable
from flatcell.cell import Action, Cell, Observation, Outcome
from flatcell.config import Settings
from flatcell.control import DualArm, PressPull, PressPullConfig, Unreachable
from flatcell.control.safety import SafeDualArm, SafetyLimits, SafetyStop, parse_box
from flatcell.errors import InvalidInput
from flatcell.perception import load_flat_area
from flatcell.storage import Store
from flatcell.vision.background import BackgroundModel


class Camera(Protocol):
    def grab(self) -> np.ndarray:
        """The newest frame, H×W×3 uint8 RGB at the cell's working size."""

    def close(self) -> None: ...


class Operator(Protocol):
    def lay(self, seed: int, fabric: str, tier: str, shape: str = "square") -> None:
        """Lay the trial's cloth (that piece) on the table and return once it lies there."""


class OperatorLink:
    """The person (or the test rig's operator, real/rig.py) who lays each trial's cloth, on a
    TCP port: one JSON line ``{"lay": {...}}`` out, ``{"ok": true}`` back. The real cell's
    reset asks before it looks, when FLATCELL_REAL_OPERATOR names ``host:port``."""

    def __init__(self, address: str, *, timeout_s: float = 600.0) -> None:
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit():
            raise InvalidInput(f"FLATCELL_REAL_OPERATOR {address!r} is not host:port")
        self.address = (host, int(port))
        self.timeout_s = timeout_s

    def lay(self, seed: int, fabric: str, tier: str, shape: str = "square") -> None:
        ask = json.dumps({"lay": {"seed": seed, "fabric": fabric, "tier": tier,
                                  "shape": shape}}) + "\n"
        try:
            with socket.create_connection(self.address, timeout=self.timeout_s) as conn, \
                    conn.makefile("rwb") as f:
                f.write(ask.encode())
                f.flush()
                answer = json.loads(f.readline(4096) or b"{}")
        except (OSError, ValueError) as exc:
            raise RuntimeError(f"the operator at {self.address[0]}:{self.address[1]} did not "
                               f"lay the cloth: {exc}") from None
        if not answer.get("ok"):
            raise RuntimeError(f"the operator could not lay seed {seed}: "
                               f"{answer.get('error', 'no answer')}")


class RealCell(Cell):
    kind = "real"

    def __init__(self, camera: Camera, arms: DualArm, calibration: Calibration, *,
                 full_area_px: int, motion: PressPullConfig = PressPullConfig(),
                 settle_s: float = 1.0, safety: SafetyLimits = SafetyLimits(),
                 operator: Operator | None = None,
                 background: BackgroundModel | None = None) -> None:
        self.camera = camera
        self.background = background  # the empty table (`flatcell perception background`)
        self.operator = operator
        # Every command reaches the driver through the safety layer; nothing else holds the
        # driver (flatcell/control/safety.py).
        self.arms = SafeDualArm(arms, safety, table_z=calibration.table_z)
        self._calibration = calibration
        self._full_area_px = full_area_px
        self.settle_s = settle_s
        self.controller = PressPull(self.arms, motion, table_z=calibration.table_z)

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def full_area_px(self) -> int:
        return self._full_area_px

    def reset(self, seed: int, fabric: str = "I", tier: str = "buckles",
              appearance: str = "clean", shape: str = "square") -> Observation:
        """The arms out of view, then what the camera sees: the operator's cloth (laid when
        asked, with an operator link; else whatever lies there). Its flat area is the one
        measured for the piece in use (`flatcell perception flat-area`)."""
        if appearance != "clean":
            raise InvalidInput(f"a real cell shows what its camera sees: appearance "
                               f"{appearance!r} needs the simulated cell")
        self.arms.clear()  # a new trial: a stop or a fault of the last one is over
        self.arms.go_home()
        if self.operator is not None:
            self.operator.lay(seed, fabric, tier, shape)
        return self.observe()

    def stop(self, reason: str) -> None:
        self.arms.stop(reason)

    def observe(self) -> Observation:
        image = self.camera.grab()
        if image.shape[:2] != (self._calibration.height, self._calibration.width):
            raise RuntimeError(f"the camera gives {image.shape[1]}×{image.shape[0]} images; "
                               f"the calibration is for {self._calibration.width}×"
                               f"{self._calibration.height}")
        return Observation(image=image, calibration=self._calibration,
                           full_area_px=self._full_area_px, background=self.background)

    def execute(self, action: Action) -> Outcome:
        self.arms.clear_fault()
        try:
            points = action.table_points(self._calibration)
        except OffTable as exc:
            return Outcome(ok=False, stop_reason="off_table", error=str(exc))
        try:
            pull = self.controller.run(points)
        except (Unreachable, SafetyStop) as exc:
            for side in ("left", "right"):
                self.arms.release(side)
            reason = exc.reason if isinstance(exc, SafetyStop) else "unreachable"
            if not self.arms.stopped:  # a person's stop leaves the arms where they halted
                self.arms.clear_fault()
                self.arms.go_home()
            return Outcome(ok=False, stop_reason=reason, error=str(exc), table_points=points)
        # The cloth settles with the arms home; the wait is in control periods, so a driver
        # keeps servoing (and a simulated twin keeps stepping) through it.
        self.arms.tick(max(1, int(round(self.settle_s / self.arms.control_period_s))))
        return Outcome(ok=True, stop_reason=pull.stop_reason, travel_m=pull.travel_m,
                       peak_force_n=pull.peak_force_n, force_trace=pull.force_trace,
                       timings_s=pull.timings_s, table_points=points)

    def close(self) -> None:
        self.camera.close()
        close = getattr(self.arms, "close", None)
        if callable(close):
            close()


def load_factory(spec: str) -> Callable[[Settings], DualArm]:
    """``module:callable``, the arm driver's factory (it gets the settings)."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise InvalidInput("no arm driver: set FLATCELL_REAL_ARMS to module:factory, a callable "
                           "that takes the settings and returns a flatcell.control.DualArm "
                           "(README: a driver for the VS-087)")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InvalidInput(f"arm driver {spec!r} cannot be loaded: {exc}") from None


def parse_crop(text: str) -> tuple[int, int, int, int] | None:
    if not text.strip():
        return None
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise InvalidInput(f"camera crop {text!r} is not x,y,w,h in pixels") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0:
        raise InvalidInput(f"camera crop {text!r}: x and y ≥ 0, w and h > 0")
    return x, y, w, h


def real_cell(settings: Settings) -> RealCell:
    """The real cell the settings describe (FLATCELL_CELL=real and FLATCELL_REAL_*)."""
    if settings.real_calibration is None or not settings.real_calibration.exists():
        raise InvalidInput("the real cell needs a calibration: run `flatcell calibrate` and set "
                           "FLATCELL_REAL_CALIBRATION to the file it wrote")
    arms = load_factory(settings.real_arms)(settings)  # first: a twin's arms start its camera
    try:  # the arms are closed again if the camera cannot be had
        camera = cell_camera(settings)
    except BaseException:
        close = getattr(arms, "close", None)
        if callable(close):
            close()
        raise
    store = Store(settings.data_dir)
    background = (BackgroundModel.load(store.background_model)
                  if store.background_model.exists() else None)
    try:
        measured = load_flat_area(store.flat_area)
    except ValueError as exc:
        camera.close()
        raise InvalidInput(str(exc)) from None
    return RealCell(camera, arms, Calibration.load(settings.real_calibration),
                    full_area_px=measured or settings.full_area_px,
                    settle_s=settings.real_settle_s, safety=safety_limits(settings),
                    operator=OperatorLink(settings.real_operator) if settings.real_operator
                    else None, background=background)


def cell_camera(settings: Settings) -> Camera:
    """The cell's camera as the settings name it (FLATCELL_REAL_CAMERA and its options)."""
    from real.camera import OpenCVCamera

    if settings.real_camera.startswith("basler:"):  # a Basler camera through pypylon
        from real.basler import camera_from_settings

        return camera_from_settings(settings)
    source: int | str = (int(settings.real_camera) if settings.real_camera.isdigit()
                         else settings.real_camera)
    return OpenCVCamera(source, crop=parse_crop(settings.real_camera_crop),
                        size=settings.image_size, exposure=settings.real_camera_exposure)


def safety_limits(settings: Settings) -> SafetyLimits:
    """The real cell's limits (FLATCELL_SAFETY_*, FLATCELL_REAL_DRY_RUN)."""
    try:
        return SafetyLimits(
            workspace={"left": parse_box(settings.safety_left_box),
                       "right": parse_box(settings.safety_right_box)},
            max_speed_m_s=settings.safety_max_speed_m_s,
            max_accel_m_s2=settings.safety_max_accel_m_s2,
            max_force_n=settings.safety_max_force_n, dry_run=settings.real_dry_run)
    except ValueError as exc:
        raise InvalidInput(f"safety settings: {exc}") from None
