"""The cell in 3D for supervisors' browsers: a viser scene hosted by the worker.

What is drawn: the table, the overhead frame, both arms posed by forward kinematics from the
simulator's joints, the pads, the top camera's frustum (with the last observation on it), and
the cloth mesh. Over it the policy's decision: the candidate points on the table, the PN map as
a texture on the table plane (learned policies), the chosen points (left green, right red), the
pull directions, and the internal force between the pads rising to its 2.5 N target.

Pacing: the simulation only copies the state into `latest` when a frame is due (every
1/fps of wall time); a publisher thread draws it. A slow browser does not slow the robot:
viser coalesces queued updates of the same property, so each client gets the newest frame it
can take. Replays of stored steps play through the same drawing code.

Threads: the job thread feeds frames, the status and decisions, the publisher draws and plays
replays, the GUI thread takes Back to live. Every write to the overlays and the status line
holds one lock (`_overlay`): viser retires a handle when its node is re-created, so a write to
one from another thread could land on a removed handle and raise, and a replay's start could
be overdrawn by a live status or decision checked just before it.

viser has no authentication: bind it to loopback; the API proxies it for supervisors.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import viser

from flatcell.calibration import Calibration
from flatcell.cell import Action
from flatcell.colours import LEFT_CANDIDATE_RGB, LEFT_RGB, RIGHT_CANDIDATE_RGB, RIGHT_RGB
from flatcell.control import TARGET_FORCE_N
from sim.arms import ARMS, JOINTS
from sim.fabrics import fabric as get_fabric
from sim.kinematics import DualArmKinematics
from sim.meshes import geom_mesh, merged, transformed
from sim.replay import Frame, interpolate, load_frames
from sim.scene import CAMERA_FOVY_DEG, CAMERA_HEIGHT_M, build_mjcf

log = logging.getLogger("flatcell.viewer")
IDLE = "**Idle**: waiting for a job"
PANEL_PX = 210  # the docked control panel's width
AIR_MOVE_S = 0.3  # how long a replay takes over a move that took no simulated time
CLOTH_RGB = (236, 236, 230)
MAP_FLOOR = 0.5  # of the min-max normalised PN map: below it, transparent
MAP_TOP = 0.15  # and so is all but this share of its brightest pixels
OVERLAY_Z = 0.0015  # just above the table, under the cloth
# The websocket subprotocol viser's own page asks for; the server refuses other versions.
VISER_PROTOCOL = f"viser-v{viser.__version__}"


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (int(round(255 * float(c))) for c in rgba[:3])
    return r, g, b


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(rotation, float).reshape(-1))
    return q


@dataclass(frozen=True)
class ReplayClip:
    """Frames of one stored step, what the GUI says while they play, the chosen points."""

    frames: list[Frame]
    label: str
    points: np.ndarray | None = None  # (2, 3) table points, left then right


class _Player:
    """Plays clips in real time, interpolating between recorded frames."""

    def __init__(self, clips: list[ReplayClip]) -> None:
        self.segments: list[tuple[ReplayClip, Frame, Frame, float]] = []
        for clip in clips:
            frames = clip.frames
            if len(frames) == 1:
                self.segments.append((clip, frames[0], frames[0], AIR_MOVE_S))
            for a, b in itertools.pairwise(frames):
                dt = b.t - a.t
                self.segments.append((clip, a, b, dt if dt > 1e-6 else AIR_MOVE_S))
        self.duration = sum(s[3] for s in self.segments)
        self.elapsed = 0.0

    def advance(self, dt: float) -> tuple[ReplayClip, Frame] | None:
        """The frame dt seconds on, or None past the end."""
        self.elapsed += dt
        if self.elapsed > self.duration or not self.segments:
            return None
        at = self.elapsed
        for clip, a, b, d in self.segments:
            if at <= d:
                return clip, interpolate(a, b, at / d)
            at -= d
        clip, _, b, _ = self.segments[-1]
        return clip, b


class CellViewer:
    """The viser server of one worker's cell. Thread-safe: the job thread feeds it frames and
    decisions, a publisher thread draws."""

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8080, fps: float = 30.0,
                 fabric: str = "I") -> None:
        self.server = viser.ViserServer(host=host, port=port, label="flatcell cell",
                                        verbose=False)
        self.period = 1.0 / fps
        self.kin = DualArmKinematics()
        self._lock = threading.Lock()  # _latest and _player
        # Held by every write to the overlays (points, pulls, candidates, PN map) and to the
        # status line and replay banner, and by what decides between live and replay.
        self._overlay = threading.RLock()
        self._latest: Frame | None = None
        self._next_capture = 0.0
        self.frames_captured = 0
        self._last_phase = ""
        self._player: _Player | None = None
        self._pn: viser.ImageHandle | None = None
        self._replay_label = ""
        # What live shows, kept while a replay plays over it and put back after: the status
        # line and the last decision (candidates, points, PN map).
        self._live_status = IDLE
        self._live_decision: tuple[Calibration, Action, tuple[np.ndarray, np.ndarray] | None,
                                   np.ndarray | None] | None = None
        self._candidates: viser.PointCloudHandle | None = None
        self._pull: viser.ArrowsHandle | None = None
        self.paused = False
        self.frames_drawn = 0
        model = mujoco.MjModel.from_xml_string(build_mjcf(get_fabric(fabric)))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self._build_scene(model, data)
        self._build_gui()
        self._stop = threading.Event()
        self._fresh = threading.Event()  # a captured frame waits to be drawn
        self._thread = threading.Thread(target=self._publish, name="viewer", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    # ---- scene -------------------------------------------------------------------------
    def _build_scene(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        self.server.initial_camera.position = (0.0, -0.74, 0.66)
        self.server.initial_camera.look_at = (0.0, 0.06, 0.0)
        # viser's default lights cast shadows: every frame then renders the shadow maps first,
        # about 0.3 s of CPU a frame in a browser without a GPU (software WebGL) even when idle.
        # The cell reads as well without them; our own two lights cast none.
        scene.configure_default_lights(cast_shadow=False)
        # Nor is the default environment map (image-based lighting) used: it is about 60% of
        # each frame in software WebGL (0.33 → 0.12 CPU-s a frame in a 1000 × 700 page in
        # headless Chromium, measured), and the cell looks the same under its own lights.
        scene.configure_environment_map(None)
        scene.add_light_ambient("/light/ambient", intensity=0.6)
        scene.add_light_directional("/light/key", intensity=1.6, position=(0.9, -0.7, 1.3))
        # Fixed geometry (table, frame): one node per geom, in world coordinates.
        for g in np.nonzero(model.geom_bodyid == 0)[0]:
            mesh = geom_mesh(model, int(g))
            if mesh is None:
                continue
            v, f = transformed(mesh, data.geom_xpos[g], _wxyz(data.geom_xmat[g]))
            scene.add_mesh_simple(f"/cell/fixed/{int(g)}", v, f, color=_rgb(model.geom_rgba[g]),
                                  flat_shading=True)
        # Moving bodies (arm links, pads): one node per body, its geoms in its frame.
        self.links: dict[str, viser.MeshHandle] = {}
        self.pads: dict[str, viser.MeshHandle] = {}
        for side in ARMS:
            for link in ["base", *[f"link{i + 1}" for i in range(len(JOINTS))]]:
                self.links[f"{side}_{link}"] = self._body_node(model, f"{side}_{link}_vis",
                                                               f"/cell/{side}/{link}")
            self.pads[side] = self._body_node(model, f"{side}_pad", f"/cell/{side}/pad")
        # The cloth: the flex's triangles, vertices replaced every frame.
        flex = 0
        adr, num = int(model.flex_elemdataadr[flex]), int(model.flex_elemnum[flex])
        faces = model.flex_elem[adr:adr + 3 * num].reshape(-1, 3).astype(np.uint32)
        vadr, nvert = int(model.flex_vertadr[flex]), int(model.flex_vertnum[flex])
        verts = data.flexvert_xpos[vadr:vadr + nvert].astype(np.float32)
        self.cloth = scene.add_mesh_simple("/cell/cloth", verts, faces, color=CLOTH_RGB,
                                           side="double")
        # The top camera: OpenCV-style frustum (looks along +z) turned to look down.
        self.frustum = scene.add_camera_frustum(
            "/cell/camera", fov=float(np.radians(CAMERA_FOVY_DEG)), aspect=1.0, scale=0.08,
            position=(0.0, 0.0, CAMERA_HEIGHT_M), wxyz=(0.0, 1.0, 0.0, 0.0), color=(40, 40, 200))
        # Overlays of the current decision and of the pull.
        self.force_line = scene.add_line_segments(
            "/overlay/force", np.zeros((1, 2, 3), np.float32), (120, 120, 120), thickness=0.004,
            visible=False)
        self.force_label = scene.add_label("/overlay/force_label", "", visible=False)
        self.chosen = {side: scene.add_icosphere(f"/overlay/chosen/{side}", radius=0.012,
                                                 color=rgb, visible=False)
                       for side, rgb in (("left", LEFT_RGB), ("right", RIGHT_RGB))}

    def _body_node(self, model: mujoco.MjModel, body: str, name: str) -> viser.MeshHandle:
        b = model.body(body).id
        geoms = [int(g) for g in np.nonzero(model.geom_bodyid == b)[0]]
        meshes = [transformed(m, model.geom_pos[g], model.geom_quat[g])
                  for g in geoms if (m := geom_mesh(model, g)) is not None]
        v, f = merged(meshes)
        return self.server.scene.add_mesh_simple(name, v, f, color=_rgb(model.geom_rgba[geoms[0]]))

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="small", show_share_button=False)
        # Docked to the right edge, beside the scene: floating, it covered the cell in the
        # dashboard's small frame. A docked panel can be collapsed to a strip.
        gui.main_panel.dock_right()
        gui.main_panel.set_width(PANEL_PX)
        self.gui_status = gui.add_markdown(IDLE)
        self.gui_phase = gui.add_markdown("")
        gui.add_markdown(f"Internal force (target {TARGET_FORCE_N} N)")
        self.gui_force = gui.add_progress_bar(0.0, color="orange")
        self.gui_replay = gui.add_markdown("", visible=False)
        self.gui_pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        self.gui_live = gui.add_button("Back to live", visible=False)

        @self.gui_pause.on_click
        def _(_event: Any) -> None:
            self.set_paused(not self.paused)

        @self.gui_live.on_click
        def _(_event: Any) -> None:
            self.stop_replay()

    def set_paused(self, paused: bool) -> None:
        self.paused = paused
        self.gui_pause.label = "Play" if paused else "Pause"
        self.gui_pause.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE

    # ---- feeding it --------------------------------------------------------------------
    def on_frame(self, cell: Any) -> None:
        """The cell's frame hook: copy the state when a frame is due (cheap otherwise)."""
        now = time.monotonic()
        if now < self._next_capture and cell.phase == self._last_phase:
            return
        if now >= self._next_capture:  # on a fixed grid, so the hook's own period does not add up
            self._next_capture = max(self._next_capture + self.period, now)
        self._last_phase = cell.phase
        self.frames_captured += 1
        frame = Frame.from_cell(cell)
        with self._lock:
            self._latest = frame
        self._fresh.set()

    def show_status(self, *, job_id: int | None, kind: str = "", trial: int | None = None,
                    step: int | None = None, coverage: float | None = None,
                    reward: float | None = None, policy: str = "") -> None:
        """The live status line; `trial` is the trial's id (as the dashboard and replays name
        it). During a replay it is kept and shown again when live resumes."""
        if job_id is None:
            content = IDLE
        else:
            lines = [f"**Job {job_id}** {kind}" + (f" · {policy}" if policy else "")]
            if trial is not None:
                lines.append(f"Trial {trial}" + (f" · step {step}" if step is not None else ""))
            if coverage is not None:
                lines.append(f"Coverage {100 * coverage:.1f}%")
            if reward is not None:
                lines.append(f"Reward {reward:+.3f}")
            content = "  \n".join(lines)
        with self._overlay:
            self._live_status = content
            if not self.replaying:
                self.gui_status.content = content

    def show_observation(self, image: np.ndarray) -> None:
        """The camera's last picture, on its frustum."""
        self.frustum.image = image
        self.frustum.format = "jpeg"

    def show_decision(self, calibration: Calibration, *, action: Action,
                      candidates_px: tuple[np.ndarray, np.ndarray] | None = None,
                      pn_map: np.ndarray | None = None) -> None:
        """The policy's choice: candidates (left, right), chosen points, pulls, its PN map.
        During a replay it is kept and drawn when live resumes."""
        with self._overlay:
            self._live_decision = (calibration, action, candidates_px, pn_map)
            if not self.replaying:
                self._draw_decision(calibration, action, candidates_px, pn_map)

    def _draw_decision(self, calibration: Calibration, action: Action,
                       candidates_px: tuple[np.ndarray, np.ndarray] | None,
                       pn_map: np.ndarray | None) -> None:
        with self._overlay:
            self._draw_decision_locked(calibration, action, candidates_px, pn_map)

    def _draw_decision_locked(self, calibration: Calibration, action: Action,
                              candidates_px: tuple[np.ndarray, np.ndarray] | None,
                              pn_map: np.ndarray | None) -> None:
        if self._candidates is not None:
            self._candidates.visible = candidates_px is not None
        if candidates_px is not None:
            pts, colors = [], []
            for side_px, rgb in zip(candidates_px, (LEFT_CANDIDATE_RGB, RIGHT_CANDIDATE_RGB),
                                    strict=True):
                if len(side_px):
                    pts.append(calibration.pixel_to_table(np.asarray(side_px, float)))
                    colors.append(np.tile(np.array(rgb, np.uint8), (len(side_px), 1)))
            if pts:
                xyz = np.concatenate(pts).astype(np.float32)
                xyz[:, 2] = OVERLAY_Z
                self._candidates = self.server.scene.add_point_cloud(
                    "/overlay/candidates", xyz, np.concatenate(colors), point_size=0.008,
                    point_shape="circle")
        self.show_points(action.table_points(calibration))
        if pn_map is not None:
            self._show_map(calibration, pn_map)
        elif self._pn is not None:
            self._pn.visible = False

    def show_points(self, points: np.ndarray | None) -> None:
        """The chosen points (left green, right red) and the pull direction from each."""
        with self._overlay:
            self._show_points_locked(points)

    def _show_points_locked(self, points: np.ndarray | None) -> None:
        if points is None:
            for h in self.chosen.values():
                h.visible = False
            if self._pull is not None:
                self._pull.visible = False
            return
        p = np.asarray(points, np.float32).reshape(2, 3).copy()
        p[:, 2] = 0.012
        for side, xyz in zip(ARMS, p, strict=True):
            self.chosen[side].position = xyz
            self.chosen[side].visible = True
        axis = p[1, :2] - p[0, :2]
        u = axis / max(float(np.linalg.norm(axis)), 1e-6)
        arrow = 0.06
        starts = p.copy()
        ends = p.copy()
        ends[0, :2] -= arrow * u
        ends[1, :2] += arrow * u
        self._pull = self.server.scene.add_arrows(
            "/overlay/pull", np.stack([starts, ends], axis=1),
            np.array([LEFT_RGB, RIGHT_RGB], np.uint8), shaft_radius=0.003, head_radius=0.008,
            head_length=0.015)

    def _show_map(self, calibration: Calibration, pn_map: np.ndarray) -> None:
        """The PN probability map as a translucent texture lying on the table where the
        camera saw it."""
        with self._overlay:
            self._show_map_locked(calibration, pn_map)

    def _show_map_locked(self, calibration: Calibration, pn_map: np.ndarray) -> None:
        m = np.asarray(pn_map, float)
        m = (m - m.min()) / max(float(m.max() - m.min()), 1e-9)
        h, w = m.shape
        W, H = calibration.width, calibration.height  # the map covers the whole image
        corners = calibration.pixel_to_table(np.array(
            [[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5]], float))
        x_axis, down = corners[1] - corners[0], corners[2] - corners[0]
        centre = corners[0] + 0.5 * (x_axis + down)
        ex, ey = x_axis / np.linalg.norm(x_axis), -down / np.linalg.norm(down)
        # The upper part of the map only (the top half of its range, and at most its brightest
        # MAP_TOP share of pixels): a faint, spread map would otherwise tint the whole table;
        # what matters to a supervisor is where the network's peaks are.
        floor = max(MAP_FLOOR, float(np.quantile(m, 1.0 - MAP_TOP)))
        shown = np.clip((m - floor) / max(1.0 - floor, 1e-6), 0.0, 1.0) ** 1.5
        rgba = np.zeros((h, w, 4), np.uint8)
        rgba[..., 0] = 255
        rgba[..., 1] = (200 * (1 - shown)).astype(np.uint8)
        rgba[..., 3] = (220 * shown).astype(np.uint8)
        if np.cross(ex, ey)[2] < 0:  # keep the texture's face up: mirror it
            rgba, ey = rgba[::-1], -ey
        rot = np.stack([ex, ey, np.cross(ex, ey)], axis=1)
        self._pn = self.server.scene.add_image(
            "/overlay/pn", rgba, float(np.linalg.norm(x_axis)), float(np.linalg.norm(down)),
            format="png", position=(float(centre[0]), float(centre[1]), OVERLAY_Z),
            wxyz=_wxyz(rot))

    # ---- replay ------------------------------------------------------------------------
    def play(self, clips: list[ReplayClip]) -> None:
        """Play stored steps in place of the live view; live resumes when they end. The live
        decision's candidates and PN map are hidden meanwhile, the status says what plays.

        The player is handed to the publisher last, once the overlays are hidden and the
        status and banner say Replaying: the publisher draws the clip's points as soon as it
        has the player, and a live decision or status must not land after the check."""
        player = _Player(clips)
        first = clips[0].label if clips else ""
        with self._overlay:
            if self._candidates is not None:
                self._candidates.visible = False
            if self._pn is not None:
                self._pn.visible = False
            self._show_points_locked(None)
            self.gui_status.content = f"**Replaying** {first}" + (
                f" (+{len(clips) - 1} more)" if len(clips) > 1 else "")
            self.gui_replay.content = f"**Replay** {first} · 0.0 / {player.duration:.1f} s"
            self.gui_replay.visible = True
            self.gui_live.visible = True
            self.set_paused(False)
            self._replay_label = ""
            with self._lock:
                self._player = player

    def play_files(self, clips: list[tuple[Path, str, np.ndarray | None]]) -> None:
        """Play stored replay records: (file, label, chosen table points) per step."""
        self.play([ReplayClip(load_frames(path), label, points) for path, label, points in clips])

    def stop_replay(self) -> None:
        """Back to live: its status and its last decision come back."""
        with self._overlay:
            self._stop_replay_locked()

    def _stop_replay_locked(self) -> None:
        with self._lock:
            was, self._player = self._player, None
        self.gui_live.visible = False
        self.gui_replay.visible = False
        self.gui_replay.content = ""
        if was is None:
            return
        self._replay_label = ""
        self.gui_status.content = self._live_status
        if self._live_decision is not None:
            self._draw_decision_locked(*self._live_decision)
        else:
            self._show_points_locked(None)

    @property
    def replaying(self) -> bool:
        return self._player is not None

    # ---- drawing -----------------------------------------------------------------------
    def draw(self, frame: Frame) -> None:
        poses = self.kin.link_poses(frame.q)
        with self.server.atomic():
            self.cloth.vertices = np.asarray(frame.cloth, np.float32)
            for name, handle in self.links.items():
                placement = poses[name]
                handle.position = placement.translation
                handle.wxyz = _wxyz(placement.rotation)
            for i, side in enumerate(ARMS):
                self.pads[side].position = frame.pads[i]
            self._draw_force(frame)
        self.frames_drawn += 1

    def _draw_force(self, frame: Frame) -> None:
        pulling = frame.phase == "pull"
        self.force_line.visible = pulling
        self.force_label.visible = pulling
        frac = float(np.clip(frame.force_n / TARGET_FORCE_N, 0.0, 1.0))
        self.gui_force.value = 100.0 * frac  # type: ignore[misc]  # viser: it has a setter
        self.gui_phase.content = f"Phase: {frame.phase} · F_int {frame.force_n:.2f} N"
        if not pulling:
            return
        seg = np.asarray(frame.pads, np.float32).copy()
        seg[:, 2] += 0.02
        colour = np.array([120 + 135 * frac, 120 + 40 * frac, 120 * (1 - frac)], np.uint8)
        self.force_line.points = seg[None]
        self.force_line.colors = np.broadcast_to(colour, (1, 2, 3)).copy()
        self.force_label.position = seg.mean(axis=0) + np.array([0, 0, 0.03], np.float32)
        self.force_label.text = f"F_int {frame.force_n:.2f} / {TARGET_FORCE_N} N"

    def _publish(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            # Draw each captured frame as it comes (capture is paced at fps), else tick at fps
            # for replays: two free-running 30 Hz clocks would drop every few frames.
            self._fresh.wait(self.period)
            self._fresh.clear()
            now = time.monotonic()
            dt, last = now - last, now
            if self.paused:
                continue
            try:
                self._tick(dt)
            except Exception:  # a drawing error must not take the worker down
                log.exception("viewer frame failed")

    def _tick(self, dt: float) -> None:
        # The overlay lock over the replay's part: the player read here is the one playing
        # until its points and banner are drawn (or it is stopped), not one that Back to live
        # or a new play() replaced meanwhile.
        with self._overlay:
            with self._lock:
                player = self._player
                frame, self._latest = ((self._latest, None) if player is None
                                       else (None, self._latest))
            if player is not None:
                got = player.advance(dt)
                if got is None:
                    self._stop_replay_locked()
                    return
                clip, frame = got
                if clip.label != self._replay_label:
                    self._replay_label = clip.label
                    self._show_points_locked(clip.points)
                self.gui_replay.content = (f"**Replay** {clip.label} · "
                                           f"{player.elapsed:.1f} / {player.duration:.1f} s")
        if frame is not None:
            self.draw(frame)

    def close(self) -> None:
        self._stop.set()
        self._fresh.set()
        self._thread.join(timeout=2)
        self.server.stop()
