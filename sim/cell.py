"""SimCell: the paper's cell in MuJoCo, behind flatcell's Cell contract.

One operation is flatcell.control's press-and-pull, run on the simulated VS-087 pair
(sim/dual_arm.py); then the cloth settles until its horizontal kinetic energy is low. Moves in
the air take no simulated time (viewers get them animated). Capabilities: snapshots, fault
drills, a frame hook, replay records and the oracle.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from flatcell.calibration import Calibration, OffTable
from flatcell.cell import Action, Cell, CellUnstable, Observation, Outcome
from flatcell.control import SIDES, PressPull, PressPullConfig, Unreachable
from flatcell.control.safety import SafeDualArm, SafetyLimits, SafetyStop
from flatcell.perception import measure_flat_area
from flatcell.policies import Policy
from flatcell.vision.background import BackgroundModel
from flatcell.vision.segment import NoFabricError, segment
from sim import library
from sim.appearance import CLEAN, Appearance, draw
from sim.crumple import crumple
from sim.dual_arm import SimDualArm
from sim.fabrics import CLOTH_SIDE_M, fabric as get_fabric
from sim.index import SceneIndex
from sim.replay import ReplayRecorder
from sim.scene import (
    CAMERA_FOVY_DEG,
    GROUP_CLOTH,
    GROUP_PADS,
    GROUP_ROBOT,
    SceneConfig,
    build_mjcf,
)
from sim.shapes import SHAPES, piece
from sim.stability import check_stable
from sim.states import COVERAGE_WINDOW, IN_VIEW_MARGIN_PX, TIERS, deformed_grid

__all__ = ["OperationConfig", "SimCell"]


@dataclass(frozen=True)
class OperationConfig:
    """The press-and-pull's settings, and what the simulated cloth and arms add to them."""

    motion: PressPullConfig = PressPullConfig()
    safety: SafetyLimits = SafetyLimits()
    grip_vertices: int = 3
    settle_min_s: float = 0.15
    settle_max_s: float = 1.0
    settle_kinetic_j: float = 3e-6  # horizontal kinetic energy of the cloth
    max_vertex_speed_m_s: float = 20.0  # above this the step is unstable
    simulate_approach: bool = False  # True: the naive baseline, pads flown with physics on
    approach_speed_m_s: float = 0.5


class SimCell(Cell):
    kind = "sim"

    def __init__(self, fabric: str = "I", *, scene: SceneConfig = SceneConfig(),
                 operation: OperationConfig = OperationConfig(), render: bool = True,
                 on_frame: Callable[[SimCell], None] | None = None,
                 library: Path | None = None) -> None:
        self.scene_config = scene
        self.op = operation
        self.on_frame = on_frame  # e.g. the 3D viewer, called every few steps
        self.phase = "idle"  # what the operation is doing: for viewers and replay records
        self.f_int = 0.0  # internal force of the pull (N), 0 outside it
        self.recorder: ReplayRecorder | None = None
        self._render = render
        self._renderer: mujoco.Renderer | None = None
        self._unstable: str | None = None
        self.library = library  # a folder of settled initial states, filled as seeds are used
        self._model_ready = False
        # What the camera's picture looks like (sim/appearance.py); clean: the paper's. A
        # textured appearance brings its own background model and flat area, captured at reset
        # as a real cell's operator would after changing the table or the fabric.
        self.appearance: Appearance = draw(CLEAN, 0)
        self.background: BackgroundModel | None = None
        self._textured = False
        self._frame = 0
        self.shape = "square"  # the cut piece (sim/shapes.py); reset changes it
        self._load(fabric)
        self.arms = SimDualArm(self, grip_vertices=operation.grip_vertices,
                               fly=operation.simulate_approach,
                               fly_speed_m_s=operation.approach_speed_m_s)
        # Every command of the controller passes the safety layer (flatcell/control/safety.py).
        self.safety = SafeDualArm(self.arms, operation.safety, table_z=0.0)
        self.controller = PressPull(self.safety, operation.motion, table_z=0.0,
                                    on_phase=self._set_phase, on_force=self._set_force)
        self._measure()

    # ---- model -------------------------------------------------------------------------
    def _load(self, code: str, shape: str | None = None) -> None:
        self.fabric = get_fabric(code)
        self.shape = self.shape if shape is None else shape
        self.model = mujoco.MjModel.from_xml_string(
            build_mjcf(self.fabric, self.scene_config, textured=self._textured,
                       shape=self.shape))
        self.data = mujoco.MjData(self.model)
        self.index = SceneIndex.of(self.model)
        cam = self.model.camera("top").id
        mujoco.mj_forward(self.model, self.data)
        size = self.scene_config.image_size
        self._calibration = Calibration.from_mujoco_camera(
            self.data.cam_xpos[cam], self.data.cam_xmat[cam], CAMERA_FOVY_DEG, size, size)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._vis = mujoco.MjvOption()
        self._vis.geomgroup[:] = 0
        self._vis.geomgroup[GROUP_CLOTH] = 1
        self._vis.flexgroup[:] = 0
        self._vis.flexgroup[GROUP_CLOTH] = 1
        if self._model_ready:
            self._measure()

    def _measure(self) -> None:
        """A_full, measured as every observation is: render the flat cloth and segment it (or
        from the camera's ground sampling distance without a renderer). Each cut piece has its
        own."""
        gsd = self._calibration.metres_per_pixel_at_table()
        area_m2 = CLOTH_SIDE_M**2 if self.shape == "square" else piece(self.shape).area_m2
        self._full_area_px = int(round(area_m2 / gsd**2))
        self._model_ready = True
        if self._render:
            mujoco.mj_resetData(self.model, self.data)
            self.home()
            self.settle(0.1, 0.1)
            self._full_area_px = segment(self.render()).area_px
        self._clean_full_area_px = self._full_area_px

    # ---- appearance --------------------------------------------------------------------
    def set_appearance(self, appearance: Appearance) -> None:
        """Render from now on with ``appearance``: the table's and the fabric's textures and
        the light; for a textured one, the empty table is captured (the background model) and
        the flat fabric's area measured through it, as ``flatcell calibrate`` does for a real
        cell. Resets the cloth (call before loading a start)."""
        if appearance.textured != self._textured:
            self._textured = appearance.textured
            self._load(self.fabric.code)
        self.appearance = appearance
        self._frame = 0
        if not appearance.textured:
            self.background = None
            self._full_area_px = self._clean_full_area_px
            return
        changed = appearance.apply(self.model)
        mujoco.mj_forward(self.model, self.data)  # the lights' new directions, for the capture
        if self._renderer is not None:
            for tid in changed:
                mujoco.mjr_uploadTexture(self.model, self._renderer._mjr_context, tid)
        if self._render:
            frames = []
            for k in range(4):  # frames of their own: the model learns the sensor's noise
                self._frame = 1_000_000 + k
                frames.append(self.render(cloth=False))
            self._frame = 0
            self.background = BackgroundModel.fit(frames)
            mujoco.mj_resetData(self.model, self.data)
            self.home()
            self.settle(0.1, 0.1)
            try:  # as `flatcell perception flat-area` measures a real cell's
                self._full_area_px = measure_flat_area(self.render(), background=self.background)
            except (NoFabricError, ValueError):
                self._full_area_px = self._clean_full_area_px

    def true_mask(self) -> np.ndarray:
        """The cloth's pixels as the camera sees them (projected triangles, with the image's
        calibration error): what segmentation should find."""
        return self._projected(np.asarray(self.appearance.shift_px))

    def _projected(self, offset_px: np.ndarray | None = None) -> np.ndarray:
        """The cloth's triangles through the camera, filled: {0, 1} at the image's size."""
        size = self.scene_config.image_size
        px = self._calibration.world_to_pixel(self.cloth())
        if offset_px is not None:
            px = px + offset_px
        canvas = np.zeros((size, size), np.uint8)
        cv2.fillPoly(canvas, list(np.round(px[self.index.elements]).astype(np.int32)), 1)
        return canvas

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def full_area_px(self) -> int:
        return self._full_area_px

    @property
    def rest_xy(self) -> np.ndarray:
        return self.index.rest_xy

    @property
    def q(self) -> dict[str, np.ndarray]:
        """The arms' joint angles by side (what replays and viewers pose the links from)."""
        return self.arms.q

    # ---- state -------------------------------------------------------------------------
    def cloth(self) -> np.ndarray:
        """(N, 3) vertex positions from qpos (flexvert_xpos lags one step behind after mj_step)."""
        idx = self.index
        return self.model.body_pos[idx.vert_body] + self.data.qpos[idx.vert_qadr[:, None]
                                                                  + np.arange(3)]

    def _set_cloth(self, pos: np.ndarray) -> None:
        base = self.model.body_pos[self.index.vert_body]
        for k in range(3):
            self.data.qpos[self.index.vert_qadr + k] = pos[:, k] - base[:, k]
        self.data.qvel[:] = 0.0

    def save_state(self) -> np.ndarray:
        """MuJoCo's integration state (cloth, mocap pads and links, active grips)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def restore_state(self, state: np.ndarray) -> None:
        # Reset first: MuJoCo's warning counters survive mj_setState, and a blow-up before
        # would make every later step read as unstable.
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._unstable = None

    # ---- capabilities ------------------------------------------------------------------
    def snapshot(self) -> bytes:
        """The integration state and the arms' joints (the IK's warm start), as .npz bytes."""
        buf = io.BytesIO()
        qs: dict[str, Any] = {f"q_{side}": self.arms.q[side] for side in SIDES}
        np.savez(buf, state=self.save_state(), fabric=self.fabric.code, shape=self.shape, **qs)
        return buf.getvalue()

    def restore(self, snapshot: bytes) -> None:
        with np.load(io.BytesIO(snapshot)) as z:
            shape = str(z["shape"]) if "shape" in z else "square"  # snapshots before shapes
            if str(z["fabric"]) != self.fabric.code or shape != self.shape:
                self._load(str(z["fabric"]), shape)
            self.restore_state(z["state"])
            for side in SIDES:
                self.arms.q[side] = z[f"q_{side}"].copy()

    def inject_fault(self, kind: str = "nan") -> None:
        """``nan``: a NaN velocity on one cloth vertex, which the next physics step finds;
        ``unreachable``: the arms refuse the next operation's first move."""
        if kind == "nan":
            self.data.qvel[self.index.vert_dadr[0]] = np.nan
        elif kind == "unreachable":
            self.arms.refuse_next = True
        else:
            raise ValueError(f"unknown fault {kind!r}; the simulated cell knows nan, unreachable")

    def set_frame_hook(self, hook: Callable[[Any], None] | None) -> None:
        self.on_frame = hook

    def start_recording(self, fps: float) -> None:
        self.recorder = ReplayRecorder(fps)
        self.recorder.capture(self)

    def stop_recording(self) -> ReplayRecorder | None:
        recorder, self.recorder = self.recorder, None
        return recorder

    def oracle(self, *, spacing_px: int, band_px: int) -> Policy:
        from sim.oracle import OraclePolicy

        return OraclePolicy(self, spacing_px=spacing_px, band_px=band_px)

    # ---- physics -----------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        check_stable(self.data, self.index.vert_dadr, self.op.max_vertex_speed_m_s)
        self._notify()

    def _notify(self) -> None:
        if self.recorder is not None:
            self.recorder.on_frame(self)
        if self.on_frame is not None:
            self.on_frame(self)

    def _set_phase(self, phase: str) -> None:
        """Mark a phase change and let the frame hook see it (a pad may have jumped)."""
        self.phase = phase
        self._notify()

    def _set_force(self, f_int: float) -> None:
        self.f_int = f_int

    def kinetic_xy(self) -> float:
        qv = self.data.qvel[self.index.vert_dadr[:, None] + np.arange(2)]
        return float(0.5 * (self.index.vert_mass[:, None] * qv**2).sum())

    def settle(self, min_s: float, max_s: float) -> float:
        dt = self.model.opt.timestep
        t0 = self.data.time
        chunk = max(1, int(round(0.02 / dt)))
        while self.data.time - t0 < max_s:
            self.step(chunk)
            if self.data.time - t0 >= min_s and self.kinetic_xy() < self.op.settle_kinetic_j:
                break
        mujoco.mj_forward(self.model, self.data)  # derived positions (and the render) current
        return self.data.time - t0

    def pad_position(self, side: str) -> np.ndarray:
        return self.arms.tool_position(side)

    def home(self) -> None:
        self.arms.go_home()

    def _release_grips(self) -> None:
        for side in SIDES:
            self.arms.release(side)

    # ---- Cell --------------------------------------------------------------------------
    def reset(self, seed: int, fabric: str = "I", tier: str = "buckles",
              appearance: Appearance | str = CLEAN, shape: str = "square") -> Observation:
        """A seeded deformed start. With a state library the settled state is loaded, not
        regenerated: the seed still decides which state, and the two are bit-identical.
        ``appearance`` (default: the clean picture) changes the picture, never the state;
        ``shape`` is the cut piece (sim/shapes.py)."""
        if tier not in TIERS:
            raise ValueError(f"unknown tier {tier!r}; choose from {TIERS}")
        if shape not in SHAPES:
            raise ValueError(f"unknown shape {shape!r}; choose from {SHAPES}")
        self.safety.clear()  # a new trial: a stop or a fault of the last one is over
        if fabric != self.fabric.code or shape != self.shape:
            self._load(fabric, shape)
            if self.appearance.textured:  # the new piece's flat area, through the table's model
                self.set_appearance(self.appearance)
        if isinstance(appearance, str):  # a set's name: its draw for this seed
            appearance = draw(appearance, seed)
        if appearance != self.appearance:
            self.set_appearance(appearance)
        path = (None if self.library is None else
                library.library_path(self.library, self.fabric, tier, seed, self.scene_config,
                                     self.shape))
        state = None if path is None else library.load(path)
        if state is not None:
            self.restore_state(state)
            self.arms.q = {side: q.copy() for side, q in self.arms.q_home.items()}  # saved at home
            return self.observe()
        self._generate(seed, tier)
        if path is not None:
            library.store(path, self.save_state())
        return self.observe()

    def _generate(self, seed: int, tier: str) -> None:
        rng = np.random.default_rng([seed, TIERS.index(tier)])
        half = piece(self.shape).half_extent_m
        low, high = COVERAGE_WINDOW[tier]
        for _attempt in range(20):
            mujoco.mj_resetData(self.model, self.data)
            self._release_grips()
            self.home()
            self._set_cloth(deformed_grid(self.rest_xy, rng, tier, half))
            mujoco.mj_forward(self.model, self.data)
            try:
                self.settle(rng.uniform(0.3, 1.5), 1.5)
                if tier == "crumpled":
                    crumple(self, rng)
                    self._release_grips()
                    self.home()
                    self.settle(0.5, 2.0)
            except CellUnstable:
                continue
            if low <= self.geometric_coverage() <= high and self.in_view(IN_VIEW_MARGIN_PX):
                self._unstable = None
                self.data.time = 0.0
                return
        raise CellUnstable(f"no stable initial state in the coverage window and the camera's "
                           f"view for seed {seed}")

    def in_view(self, margin_px: int) -> bool:
        """Whether the cloth lies at least ``margin_px`` inside the top camera's picture."""
        m, k = self._projected(), margin_px
        return not (m[:k].any() or m[-k:].any() or m[:, :k].any() or m[:, -k:].any())

    def reset_to(self, cloth: np.ndarray, settle_s: float = 0.5) -> Observation:
        """Start from a given cloth shape ((N, 3) vertex positions), settled: for tests and
        tools."""
        mujoco.mj_resetData(self.model, self.data)
        self._release_grips()
        self.home()
        self._set_cloth(np.asarray(cloth, dtype=float))
        mujoco.mj_forward(self.model, self.data)
        self.settle(settle_s, settle_s)
        self._unstable = None
        self.data.time = 0.0
        return self.observe()

    def observe(self) -> Observation:
        if self._unstable is not None:
            raise CellUnstable(f"the cell needs a reset: {self._unstable}")
        info: dict[str, Any] = {"geometric_coverage": self.geometric_coverage(),
                                "sim_time_s": float(self.data.time)}
        if self.appearance.textured:
            info["appearance"] = self.appearance.as_dict()
        self._frame += 1
        return Observation(image=self.render(), calibration=self._calibration,
                           full_area_px=self.full_area_px, info=info, background=self.background)

    def render(self, camera: str = "top", size: tuple[int, int] | None = None, *,
               cloth: bool = True, arms: bool = False) -> np.ndarray:
        """The camera's picture. ``cloth=False``: the empty table (a background model's frame);
        ``arms=True``: the arms and pads too (the top camera leaves them out: they wait out of
        view while it looks)."""
        if not self._render:
            raise RuntimeError("this SimCell was made with render=False")
        h, w = size or (self.scene_config.image_size, self.scene_config.image_size)
        if camera != "top":
            with mujoco.Renderer(self.model, h, w) as r:
                r.update_scene(self.data, camera)
                return r.render().copy()
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, h, w)
        self._vis.flexgroup[GROUP_CLOTH] = int(cloth)
        self._vis.geomgroup[GROUP_PADS] = self._vis.geomgroup[GROUP_ROBOT] = int(arms)
        self._renderer.update_scene(self.data, camera, scene_option=self._vis)
        self._vis.flexgroup[GROUP_CLOTH] = 1
        self._vis.geomgroup[GROUP_PADS] = self._vis.geomgroup[GROUP_ROBOT] = 0
        return self.appearance.develop(self._renderer.render().copy(), self._frame)

    def geometric_coverage(self) -> float:
        """The cloth's projected area through the camera over the flat area of the clean
        picture: the generator's coverage window, and a cross-check of the segmentation. Not
        over the flat area measured through an appearance's background model: that is
        perception's, and a start must not depend on the picture."""
        return float(self._projected().sum()) / self._clean_full_area_px

    def hover(self, action: Action) -> None:
        """Both pads 3 cm over the cloth at their points (for pictures)."""
        points = action.table_points(self._calibration)
        self.arms.servo({side: np.array([*p[:2], self.arms.surface_height(p[:2]) + 0.03])
                         for side, p in zip(SIDES, points, strict=True)})
        mujoco.mj_forward(self.model, self.data)

    def execute(self, action: Action) -> Outcome:
        wall0 = time.perf_counter()
        self.safety.clear_fault()
        try:
            points = action.table_points(self._calibration)
        except OffTable as exc:
            return Outcome(ok=False, stop_reason="off_table", error=str(exc))
        try:
            pull = self.controller.run(points)
            t = time.perf_counter()
            self._set_phase("settle")
            settled = self.settle(self.op.settle_min_s, self.op.settle_max_s)
            self._set_phase("idle")
        except Unreachable as exc:
            self._release_grips()
            self.home()
            return Outcome(ok=False, stop_reason="unreachable", error=str(exc), table_points=points)
        except SafetyStop as exc:  # halted: let go, and home unless a person stopped the cell
            self._release_grips()
            if not self.safety.stopped:
                self.home()
            return Outcome(ok=False, stop_reason=exc.reason, error=str(exc), table_points=points,
                           timings_s={"total": time.perf_counter() - wall0})
        except CellUnstable as exc:
            self._unstable = str(exc)
            return Outcome(ok=False, stop_reason="unstable", error=str(exc), table_points=points,
                           timings_s={"total": time.perf_counter() - wall0})
        finally:
            self.phase, self.f_int = "idle", 0.0
        timings = dict(pull.timings_s)
        timings["release_settle"] = timings.pop("release") + time.perf_counter() - t
        timings["settle_sim_s"] = settled
        timings["total"] = time.perf_counter() - wall0
        return Outcome(ok=True, stop_reason=pull.stop_reason, travel_m=pull.travel_m,
                       peak_force_n=pull.peak_force_n, force_trace=pull.force_trace,
                       timings_s=timings, table_points=points)

    def stop(self, reason: str) -> None:
        self.safety.stop(reason)

    def forward(self) -> None:
        """Derived positions (contacts, the render) current after a pose was set by hand."""
        mujoco.mj_forward(self.model, self.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
