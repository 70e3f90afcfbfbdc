"""SimCell: the paper's cell in MuJoCo, behind flatcell's Cell interface.

One operation (paper §3.3.1, reference notes' timings): both pads go above their points (moves
in the air take no simulated time; viewers get them animated), descend and press, grip the cloth,
pull apart along the line between them under dual-arm admittance control in the internal-force
frame until the internal force reaches 2.5 N or a travel limit, hold, release, lift, and the cloth
settles until its horizontal kinetic energy is low.

Grip model: friction alone slips on MuJoCo flex cloth (the pads dragged it 10–56% of their
travel), so while a pad presses, the cloth vertices under it are tied to it by connect
(ball-joint) equality constraints, made active at grip and inactive at release. This is a model
choice standing in for the soft pad's grip on a real table.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pinocchio as pin

from flatcell.calibration import Calibration, OffTable
from flatcell.cell import Action, Cell, CellUnstable, Observation, Outcome
from flatcell.vision.segment import segment
from sim.arms import ARMS, JOINTS
from sim.fabrics import CLOTH_SIDE_M, fabric as get_fabric
from sim.kinematics import DualArmKinematics, IKError
from sim.replay import ReplayRecorder
from sim.scene import (
    CAMERA_FOVY_DEG,
    GROUP_CLOTH,
    SceneConfig,
    build_mjcf,
)
from sim.states import STATES_VERSION, TIERS, VERTEX_RADIUS_M, deformed_grid


@dataclass(frozen=True)
class OperationConfig:
    hover_m: float = 0.01  # pads start this far above the cloth under them
    descend_speed_m_s: float = 0.25
    descend_max_s: float = 0.8
    floor_m: float = 0.0025  # the pad face never goes lower (the cloth is 4 mm of vertices)
    press_force_n: float = 3.0  # normal force set point of the press
    pull_height_m: float = 0.0042  # pad face height while pulling: on the cloth, not into it
    grip_vertices: int = 3
    hold_s: float = 0.02
    pull_speed_m_s: float = 0.2  # relative to the other pad: each pad moves half of this
    target_force_n: float = 2.5
    travel_limit_m: float = 0.10  # per pad
    force_window_s: float = 0.04
    ramp_s: float = 0.05  # the pull accelerates to full speed over this time
    lift_s: float = 0.05
    lift_m: float = 0.05
    settle_min_s: float = 0.15
    settle_max_s: float = 1.0
    settle_kinetic_j: float = 3e-6  # horizontal kinetic energy of the cloth
    max_vertex_speed_m_s: float = 20.0  # above this the step is unstable
    simulate_approach: bool = False  # True: the naive baseline, pads flown with physics on
    approach_speed_m_s: float = 0.5


HOME = {"left": np.array([-0.45, 0.0, 0.2]), "right": np.array([0.45, 0.0, 0.2])}


class SimCell(Cell):
    def __init__(self, fabric: str = "I", *, scene: SceneConfig = SceneConfig(),
                 operation: OperationConfig = OperationConfig(), render: bool = True,
                 on_frame: Callable[[SimCell], None] | None = None,
                 library: Path | None = None) -> None:
        self.scene_config = scene
        self.op = operation
        self.kin = DualArmKinematics()
        self.q = {side: np.zeros(len(JOINTS)) for side in ARMS}
        self.q_home = {side: self.kin.solve(side, HOME[side], self.q[side]).q for side in ARMS}
        self.on_frame = on_frame  # e.g. the 3D viewer, called every few steps
        self.phase = "idle"  # what the operation is doing: for viewers and replay records
        self.f_int = 0.0  # internal force of the pull (N), 0 outside it
        self.recorder: ReplayRecorder | None = None
        self._render = render
        self._renderer: mujoco.Renderer | None = None
        self._unstable: str | None = None
        self.library = library  # a folder of settled initial states, filled as seeds are used
        self._load(fabric)

    # ---- model -------------------------------------------------------------------------
    def _load(self, code: str) -> None:
        self.fabric = get_fabric(code)
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(self.fabric, self.scene_config))
        self.data = mujoco.MjData(self.model)
        m = self.model
        flex = 0
        self.vert_adr = int(m.flex_vertadr[flex])
        self.nvert = int(m.flex_vertnum[flex])
        self.vert_body = m.flex_vertbodyid[self.vert_adr:self.vert_adr + self.nvert].copy()
        self.vert_qadr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self.vert_body])
        self.vert_dadr = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self.vert_body])
        self.vert_mass = m.body_mass[self.vert_body].copy()
        self.rest_xy = m.body_pos[self.vert_body][:, :2].copy()
        self.elements = m.flex_elem[m.flex_elemdataadr[flex]:
                                    m.flex_elemdataadr[flex] + 3 * m.flex_elemnum[flex]].reshape(-1, 3)
        self.mocap = {name: m.body_mocapid[m.body(name).id] for name in
                      [f"{s}_pad" for s in ARMS] + [f"{s}_base_vis" for s in ARMS] +
                      [f"{s}_link{i + 1}_vis" for s in ARMS for i in range(len(JOINTS))]}
        self.pad_geom = {s: m.geom(f"{s}_pad").id for s in ARMS}
        self.grip_eq = {s: np.array([m.equality(f"grip_{s}_{i}").id for i in range(self.nvert)])
                        for s in ARMS}
        cam = m.camera("top").id
        mujoco.mj_forward(m, self.data)
        size = self.scene_config.image_size
        self._calibration = Calibration.from_mujoco_camera(
            self.data.cam_xpos[cam], self.data.cam_xmat[cam], CAMERA_FOVY_DEG, size, size)
        gsd = self._calibration.metres_per_pixel_at_table()
        self.full_area_px = int(round((CLOTH_SIDE_M / gsd) ** 2))  # refined below if rendering
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._vis = mujoco.MjvOption()
        self._vis.geomgroup[:] = 0
        self._vis.geomgroup[GROUP_CLOTH] = 1
        self._vis.flexgroup[:] = 0
        self._vis.flexgroup[GROUP_CLOTH] = 1
        if self._render:
            self.full_area_px = self._measure_flat_area()

    def _measure_flat_area(self) -> int:
        """A_full, measured as every observation is: render the flat cloth and segment it."""
        mujoco.mj_resetData(self.model, self.data)
        self.home()
        self.settle(0.1, 0.1)
        return segment(self.render()).area_px

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    # ---- state -------------------------------------------------------------------------
    def cloth(self) -> np.ndarray:
        """(N, 3) vertex positions from qpos (flexvert_xpos lags one step behind after mj_step)."""
        return self.model.body_pos[self.vert_body] + self.data.qpos[self.vert_qadr[:, None]
                                                                   + np.arange(3)]

    def _set_cloth(self, pos: np.ndarray) -> None:
        base = self.model.body_pos[self.vert_body]
        for k in range(3):
            self.data.qpos[self.vert_qadr + k] = pos[:, k] - base[:, k]
        self.data.qvel[:] = 0.0

    def save_state(self) -> np.ndarray:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def restore_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._unstable = None

    def _check(self) -> None:
        qv = self.data.qvel[self.vert_dadr[:, None] + np.arange(3)]
        if not (np.isfinite(self.data.qpos).all() and np.isfinite(qv).all()):
            raise CellUnstable(f"NaN in the cloth state at t={self.data.time:.3f} s")
        speed = float(np.linalg.norm(qv, axis=1).max())
        if speed > self.op.max_vertex_speed_m_s:
            raise CellUnstable(f"cloth vertex at {speed:.1f} m/s at t={self.data.time:.3f} s")
        for kind in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                     mujoco.mjtWarning.mjWARN_BADQACC):
            if self.data.warning[kind].number > 0:
                # MuJoCo has already reset the data; what it found is in the warning's name.
                raise CellUnstable(f"MuJoCo found NaN or huge values ({kind.name}) and "
                                   f"reset the simulation")

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        self._check()
        self._notify()

    def _notify(self) -> None:
        if self.recorder is not None:
            self.recorder.on_frame(self)
        if self.on_frame is not None:
            self.on_frame(self)

    def start_recording(self, fps: float) -> None:
        self.recorder = ReplayRecorder(fps)
        self.recorder.capture(self)

    def stop_recording(self) -> ReplayRecorder | None:
        recorder, self.recorder = self.recorder, None
        return recorder

    def _set_phase(self, phase: str) -> None:
        """Mark a phase change and let the frame hook see it (a pad may have jumped)."""
        self.phase = phase
        self._notify()

    def kinetic_xy(self) -> float:
        qv = self.data.qvel[self.vert_dadr[:, None] + np.arange(2)]
        return float(0.5 * (self.vert_mass[:, None] * qv**2).sum())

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

    # ---- arms and pads -----------------------------------------------------------------
    def _pose_arm(self, side: str, q: np.ndarray) -> None:
        self.q[side] = q
        kin = self.kin
        qfull = np.zeros(kin.model.nq)
        qfull[kin.idx_q[side]] = q
        pin.framesForwardKinematics(kin.model, kin.data, qfull)
        self._set_mocap(f"{side}_base_vis", kin.data.oMf[kin.frame_ids[f"{side}_base"]])
        for i in range(len(JOINTS)):
            self._set_mocap(f"{side}_link{i + 1}_vis",
                            kin.data.oMf[kin.frame_ids[f"{side}_link{i + 1}"]])

    def _set_mocap(self, body: str, placement) -> None:  # type: ignore[no-untyped-def]
        mid = self.mocap[body]
        self.data.mocap_pos[mid] = placement.translation
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, placement.rotation.reshape(-1))
        self.data.mocap_quat[mid] = quat

    def _place_pad(self, side: str, point: np.ndarray) -> None:
        """The pad's contact face at ``point``, the arm posed by IK to carry it there.

        IK starts from the arm's current joints (a smooth path); if that local solve fails it
        starts again from the home pose before giving up.
        """
        try:
            sol = self.kin.solve(side, point, self.q[side])
        except IKError:
            sol = self.kin.solve(side, point, self.q_home[side])
        self._pose_arm(side, sol.q)
        mid = self.mocap[f"{side}_pad"]
        self.data.mocap_pos[mid] = point
        self.data.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)

    def pad_position(self, side: str) -> np.ndarray:
        return self.data.mocap_pos[self.mocap[f"{side}_pad"]].copy()

    def home(self) -> None:
        for side in ARMS:
            self._pose_arm(side, self.q_home[side])
            mid = self.mocap[f"{side}_pad"]
            self.data.mocap_pos[mid] = HOME[side]
            self.data.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, self.data)

    # ---- Cell --------------------------------------------------------------------------
    def reset(self, seed: int, fabric: str = "I", tier: str = "buckles") -> Observation:
        """A seeded deformed start. With a state library the settled state is loaded, not
        regenerated: the seed still decides which state, and the two are bit-identical."""
        if tier not in TIERS:
            raise ValueError(f"unknown tier {tier!r}; choose from {TIERS}")
        if fabric != self.fabric.code:
            self._load(fabric)
        cached = self._library_path(seed, tier)
        if cached is not None and cached.exists():
            self.restore_state(np.load(cached)["state"])
            self.q = {side: q.copy() for side, q in self.q_home.items()}  # as saved: at home
            return self.observe()
        self._generate(seed, tier)
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            tmp = cached.with_suffix(".tmp.npz")
            np.savez(tmp, state=self.save_state())
            tmp.replace(cached)
        return self.observe()

    def _library_path(self, seed: int, tier: str) -> Path | None:
        if self.library is None:
            return None
        c = self.scene_config
        key = (f"{STATES_VERSION}-{self.fabric.code}-{tier}-g{c.grid}-dt{c.timestep}"
               f"-it{c.iterations}")
        return self.library / key / f"{seed}.npz"

    def _generate(self, seed: int, tier: str) -> None:
        rng = np.random.default_rng([seed, TIERS.index(tier)])
        for _attempt in range(20):
            mujoco.mj_resetData(self.model, self.data)
            self._release_grips()
            self.home()
            self._set_cloth(deformed_grid(self.rest_xy, rng, tier))
            mujoco.mj_forward(self.model, self.data)
            try:
                self.settle(rng.uniform(0.3, 1.5), 1.5)
            except CellUnstable:
                continue
            if 0.60 <= self.geometric_coverage() <= 0.92:
                self._unstable = None
                self.data.time = 0.0
                return
        raise CellUnstable(f"no stable initial state in the coverage window for seed {seed}")

    def reset_to(self, cloth: np.ndarray, settle_s: float = 0.5) -> Observation:
        """Start from a given cloth shape ((N, 3) vertex positions), settled: for tests and tools."""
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
        info = {"geometric_coverage": self.geometric_coverage(), "full_area_px": self.full_area_px,
                "sim_time_s": float(self.data.time)}
        return Observation(image=self.render(), calibration=self._calibration, info=info)

    def render(self, camera: str = "top", size: tuple[int, int] | None = None) -> np.ndarray:
        if not self._render:
            raise RuntimeError("this SimCell was made with render=False")
        h, w = size or (self.scene_config.image_size, self.scene_config.image_size)
        if camera != "top":
            with mujoco.Renderer(self.model, h, w) as r:
                r.update_scene(self.data, camera)
                return r.render().copy()
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, h, w)
        self._renderer.update_scene(self.data, camera, scene_option=self._vis)
        return self._renderer.render().copy()

    def geometric_coverage(self) -> float:
        """The cloth's projected area through the camera over the flat area: a cross-check."""
        size = self.scene_config.image_size
        px = self._calibration.world_to_pixel(self.cloth())
        canvas = np.zeros((size, size), np.uint8)
        tris = np.round(px[self.elements]).astype(np.int32)
        cv2.fillPoly(canvas, list(tris), 1)
        return float(canvas.sum()) / self.full_area_px

    def hover(self, action: Action) -> None:
        """Both pads over their points, as at the start of an operation (for pictures)."""
        points = self._calibration.pixel_to_table(np.array([action.left, action.right]))
        for side, p in zip(ARMS, points, strict=True):
            self._place_pad(side, np.array([*p[:2], self._surface_z(p[:2]) + 0.03]))
        mujoco.mj_forward(self.model, self.data)

    def execute(self, action: Action) -> Outcome:
        timings: dict[str, float] = {}
        wall0 = time.perf_counter()
        try:
            points = self._calibration.pixel_to_table(np.array([action.left, action.right]))
        except OffTable as exc:
            return Outcome(ok=False, stop_reason="off_table", error=str(exc))
        try:
            return self._press_and_pull(points, timings, wall0)
        except IKError as exc:
            self._release_grips()
            self.home()
            return Outcome(ok=False, stop_reason="unreachable", error=str(exc), table_points=points)
        except CellUnstable as exc:
            self._unstable = str(exc)
            return Outcome(ok=False, stop_reason="unstable", error=str(exc), table_points=points,
                           timings_s={"total": time.perf_counter() - wall0})
        finally:
            self.phase, self.f_int = "idle", 0.0

    # ---- one operation -----------------------------------------------------------------
    def _surface_z(self, xy: np.ndarray) -> float:
        """Top of the cloth under a point: the highest of the three nearest vertices."""
        cloth = self.cloth()
        near = np.argsort(np.linalg.norm(cloth[:, :2] - xy, axis=1))[:3]
        return float(cloth[near, 2].max() + VERTEX_RADIUS_M)

    def _grip(self, side: str) -> np.ndarray:
        pad = self.pad_position(side)
        cloth = self.cloth()
        d = np.linalg.norm(cloth[:, :2] - pad[:2], axis=1)
        under = np.argsort(d)[: self.op.grip_vertices]
        for v in under:
            eq = self.grip_eq[side][v]
            self.model.eq_data[eq, 0:3] = cloth[v] - pad  # anchor in the pad's frame
            self.model.eq_data[eq, 3:6] = 0.0  # the vertex body's origin is the vertex
            self.data.eq_active[eq] = 1
        return under

    def _release_grips(self) -> None:
        for side in ARMS:
            self.data.eq_active[self.grip_eq[side]] = 0

    def _pad_force(self, side: str) -> np.ndarray:
        """Force the cloth exerts on a pad: grip constraint forces plus contact forces."""
        d, m = self.data, self.model
        total = np.zeros(3)
        active = set(self.grip_eq[side][d.eq_active[self.grip_eq[side]] == 1].tolist())
        if active:
            rows = np.nonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                              & np.isin(d.efc_id, list(active)))[0]
            # Connect rows come in xyz triples in world axes; efc_force acts on body1 (pad)
            # with the sign of J = J_body1 − J_body2.
            total += d.efc_force[rows].reshape(-1, 3).sum(axis=0)
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            pad = self.pad_geom[side]
            f6 = np.empty(6)
            for i in np.nonzero((geoms[:, 0] == pad) | (geoms[:, 1] == pad))[0]:
                mujoco.mj_contactForce(m, d, int(i), f6)
                world = d.contact.frame[i].reshape(3, 3).T @ f6[:3]
                total += world if geoms[i, 0] == pad else -world
        return total

    def _press_and_pull(self, points: np.ndarray, timings: dict[str, float],
                        wall0: float) -> Outcome:
        op, dt = self.op, self.model.opt.timestep
        self._set_phase("start")
        targets = {}
        for side, p in zip(ARMS, points, strict=True):
            xy = p[:2]
            targets[side] = (xy, self._surface_z(xy))
        hover = {side: np.array([*xy, z + op.hover_m]) for side, (xy, z) in targets.items()}
        if op.simulate_approach:  # the naive way: fly the pads there with the physics running
            start = {s: self.pad_position(s) for s in ARMS}
            dist = max(float(np.linalg.norm(hover[s] - start[s])) for s in ARMS)
            n = max(1, int(dist / (op.approach_speed_m_s * dt)))
            for k in range(1, n + 1):
                for side in ARMS:
                    self._place_pad(side, start[side] + (hover[side] - start[side]) * k / n)
                self.step()
        for side in ARMS:  # moves in the air take no simulated time; viewers animate them
            self._place_pad(side, hover[side])
        mujoco.mj_forward(self.model, self.data)
        self._set_phase("press")
        timings["approach"] = time.perf_counter() - wall0

        # Descend until the pad presses the cloth with the set normal force (or reaches
        # the table), both arms at once.
        t = time.perf_counter()
        step_m = op.descend_speed_m_s * dt
        pressed = {side: False for side in ARMS}
        for _ in range(int(op.descend_max_s / dt)):
            for side in ARMS:
                if pressed[side]:
                    continue
                p = self.pad_position(side)
                if self._pad_force(side)[2] >= op.press_force_n or p[2] <= op.floor_m:
                    pressed[side] = True
                    continue
                p[2] = max(p[2] - step_m, op.floor_m)
                self._place_pad(side, p)
            if all(pressed.values()):
                break
            self.step()
        for side in ARMS:
            self._grip(side)
            # Hold the gripped cloth with the pad face at the cloth's top: the pull then drags
            # the cloth over the table instead of squeezing it against the table.
            p = self.pad_position(side)
            p[2] = max(p[2], op.pull_height_m)
            self._place_pad(side, p)
        self.step(max(1, int(round(op.hold_s / dt))))
        timings["press"] = time.perf_counter() - t

        # Pull apart along the line between the pads, in the internal-force frame Σ_int.
        t = time.perf_counter()
        self._set_phase("pull")
        left, right = self.pad_position("left"), self.pad_position("right")
        axis = right[:2] - left[:2]
        span = float(np.linalg.norm(axis))
        u = axis / span if span > 1e-6 else np.array([1.0, 0.0])
        window = max(1, int(round(op.force_window_s / dt)))
        history: list[float] = []
        trace = []
        travel, stop = 0.0, "travel"
        while travel < op.travel_limit_m:
            f_l, f_r = self._pad_force("left"), self._pad_force("right")
            # Internal force: the part of the pads' forces that pulls them towards each
            # other (tension), averaged over both pads.
            tension = 0.5 * (float(f_l[:2] @ u) - float(f_r[:2] @ u))
            history.append(tension)
            f_int = float(np.mean(history[-window:]))
            self.f_int = f_int
            trace.append((self.data.time, f_int))
            if f_int >= op.target_force_n and len(history) >= window:
                stop = "force"
                break
            # Admittance along the internal axis: ramp up from rest, slow down as the force
            # nears the target.
            ramp = min(1.0, (len(history) * dt) / op.ramp_s)
            speed = 0.5 * op.pull_speed_m_s * ramp * float(
                np.clip(1.0 - f_int / op.target_force_n, 0.25, 1.0))
            step = speed * dt
            travel += step
            for side, sign in (("left", -1.0), ("right", 1.0)):
                p = self.pad_position(side)
                p[:2] += sign * step * u
                self._place_pad(side, p)
            self.step()
        self.step(max(1, int(round(op.hold_s / dt))))
        timings["pull"] = time.perf_counter() - t

        # Release, lift, settle.
        t = time.perf_counter()
        self._release_grips()
        self.f_int = 0.0
        self._set_phase("release")
        steps = max(1, int(round(op.lift_s / dt)))
        start = {s: self.pad_position(s) for s in ARMS}
        for k in range(1, steps + 1):
            for side in ARMS:
                p = start[side].copy()
                p[2] += op.lift_m * k / steps
                self._place_pad(side, p)
            self.step()
        self.home()
        self._set_phase("settle")
        settled = self.settle(op.settle_min_s, op.settle_max_s)
        self._set_phase("idle")
        timings["release_settle"] = time.perf_counter() - t
        timings["settle_sim_s"] = settled
        timings["total"] = time.perf_counter() - wall0
        forces = np.array(trace) if trace else np.zeros((0, 2))
        return Outcome(ok=True, stop_reason=stop, travel_m=travel,
                       peak_force_n=float(forces[:, 1].max()) if len(forces) else 0.0,
                       force_trace=forces, timings_s=timings, table_points=points)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
