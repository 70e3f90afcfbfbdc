"""The viser scene of the cell: built from the MuJoCo model, posed from the simulator's joints,
paced, bound to loopback; the replay records it plays."""

from __future__ import annotations

import dataclasses
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bench.server import free_port
from flatcell.cell import Action
from flatcell.perception import perceive
from sim.arms import ARMS, JOINTS
from sim.cell import SimCell
from sim.meshes import box, capsule, cylinder, geom_mesh
from sim.replay import Frame, ReplayRecorder, interpolate, load_frames
from sim.viewer import OVERLAY_Z, CellViewer, ReplayClip, _Player
from tests.helpers import PATIENCE_S

pytestmark = pytest.mark.heavy


@pytest.fixture(scope="module")
def viewer() -> Iterator[CellViewer]:
    v = CellViewer(host="127.0.0.1", port=free_port(), fps=30.0)
    yield v
    v.close()


def test_primitive_meshes_have_the_geoms_sizes() -> None:
    v, f = box(np.array([0.1, 0.2, 0.3]))
    assert np.allclose(v.max(axis=0), [0.1, 0.2, 0.3]) and len(f) == 12
    v, f = cylinder(0.05, 0.2)
    assert np.isclose(np.linalg.norm(v[:, :2], axis=1).max(), 0.05)
    assert np.allclose([v[:, 2].min(), v[:, 2].max()], [-0.2, 0.2])
    v, _ = capsule(0.05, 0.2)  # the caps add the radius at each end
    assert np.allclose([v[:, 2].min(), v[:, 2].max()], [-0.25, 0.25], atol=1e-6)
    assert f.max() < len(cylinder(0.05, 0.2)[0])


def test_the_table_is_drawn_below_the_overlays_that_lie_on_it(cell: SimCell) -> None:
    table = mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    mesh = geom_mesh(cell.model, table)
    assert mesh is not None
    top = float(mesh[0][:, 2].max())
    assert top == pytest.approx(0.0)  # the plane's surface, as MuJoCo has it
    assert OVERLAY_Z - top >= 0.0015  # no depth fighting with the PN map and candidates


def test_arms_are_posed_from_the_simulators_joints(viewer: CellViewer, cell: SimCell) -> None:
    cell.reset(5000, "I", "buckles")
    cell.hover(Action(left=(110.0, 128.0), right=(150.0, 128.0)))  # arms away from home
    viewer.draw(Frame.from_cell(cell))
    for side in ARMS:
        for link in ["base", *[f"link{i + 1}" for i in range(len(JOINTS))]]:
            body = cell.model.body(f"{side}_{link}_vis").id
            handle = viewer.links[f"{side}_{link}"]
            assert np.allclose(handle.position, cell.data.xpos[body], atol=1e-5), (side, link)
            assert abs(abs(float(np.dot(handle.wxyz, cell.data.xquat[body]))) - 1) < 1e-5
        assert np.allclose(viewer.pads[side].position, cell.pad_position(side), atol=1e-6)
    assert np.allclose(viewer.cloth.vertices, cell.cloth(), atol=1e-6)
    assert len(viewer.cloth.vertices) == cell.index.nvert


class SteppedClock:
    """`time` for sim.viewer with a monotonic clock the test moves: capture pacing is checked
    on simulated time, not on how fast this machine happens to loop."""

    def __init__(self) -> None:
        self.now = time.monotonic()

    def monotonic(self) -> float:
        return self.now

    def __getattr__(self, name: str) -> object:
        return getattr(time, name)


def test_frames_are_copied_only_when_due(viewer: CellViewer, cell: SimCell,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.viewer

    cell.reset(5001, "I", "buckles")
    clock = SteppedClock()
    monkeypatch.setattr(sim.viewer, "time", clock)
    viewer._latest, viewer._next_capture = None, 0.0
    viewer.on_frame(cell)  # the first call captures and starts the 30 Hz grid
    before = viewer.frames_captured
    for _ in range(500):  # a tight loop, as the physics steps call it: every 1 ms for 0.5 s
        clock.now += 0.001
        viewer.on_frame(cell)
    assert 15 <= viewer.frames_captured - before <= 16  # 30 Hz over 0.5 s, however often called
    before = viewer.frames_captured
    for _ in range(250):  # called every 12 ms for 3 s: still 30 Hz on average
        clock.now += 0.012
        viewer.on_frame(cell)
    assert 89 <= viewer.frames_captured - before <= 91
    before = viewer.frames_captured
    clock.now += 0.001  # not due, but the phase changed: a frame for the phase change
    monkeypatch.setattr(viewer, "_last_phase", "not " + str(cell.phase))
    viewer.on_frame(cell)
    assert viewer.frames_captured - before == 1


def test_an_operation_is_recorded_and_replays(cell: SimCell, tmp_path: Path) -> None:
    obs = cell.reset(5002, "I", "buckles")
    seen = perceive(obs.image, full_area_px=cell.full_area_px)
    c = seen.candidates
    cell.start_recording(10.0)
    out = cell.execute(Action(left=tuple(map(float, c.left[len(c.left) // 2])),
                              right=tuple(map(float, c.right[len(c.right) // 2]))))
    rec = cell.stop_recording()
    assert out.ok and isinstance(rec, ReplayRecorder) and rec.usable
    phases = [f.phase for f in rec.frames]
    for phase in ("start", "press", "pull", "release", "settle", "idle"):
        assert phase in phases
    assert max(f.force_n for f in rec.frames) > 1.0  # the force rose while pulling
    times = np.array([f.t for f in rec.frames])
    assert np.all(np.diff(times) >= 0)
    # A few frames per simulated second, plus the phase changes.
    assert len(rec.frames) <= 10 * times[-1] + 12
    path = tmp_path / "step0.npz"
    rec.save(path)
    assert path.stat().st_size < 150_000
    back = load_frames(path)
    assert len(back) == len(rec.frames)
    assert np.allclose(back[-1].cloth, cell.cloth(), atol=1e-6)
    assert np.allclose(back[3].q["left"], rec.frames[3].q["left"])
    # The player takes the recorded time, and time for moves that took none.
    player = _Player([ReplayClip(back, "trial 1 step 0")])
    assert player.duration >= times[-1] - times[0]
    steps = 0
    while player.advance(1 / 30) is not None:
        steps += 1
    assert steps == pytest.approx(player.duration * 30, abs=2)


def test_interpolation_is_linear_between_frames() -> None:
    n = 4
    a = Frame(0.0, np.zeros((n, 3), np.float32), {s: np.zeros(6, np.float32) for s in ARMS},
              np.zeros((2, 3), np.float32), 0.0, "pull")
    b = Frame(1.0, np.ones((n, 3), np.float32), {s: np.ones(6, np.float32) for s in ARMS},
              np.ones((2, 3), np.float32), 2.0, "pull")
    m = interpolate(a, b, 0.25)
    assert m.t == 0.25 and np.allclose(m.cloth, 0.25) and m.force_n == 0.5
    assert np.allclose(m.q["right"], 0.25)


def test_the_pn_map_lies_where_the_camera_saw_it(viewer: CellViewer, cell: SimCell) -> None:
    obs = cell.reset(5000, "I", "buckles")
    cal = obs.calibration
    viewer.show_decision(cal, action=Action.from_array([100.0, 128, 156, 128]), pn_map=np.eye(64))
    pn = viewer._pn
    assert pn is not None and pn.visible
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(pn.wxyz, float))
    rot = rot.reshape(3, 3)
    # The texture's top-left corner (local −x/2, +y/2) is where pixel (−½, −½) meets the table.
    corner = np.asarray(pn.position) + rot @ np.array([-pn.render_width / 2,
                                                       pn.render_height / 2, 0.0])
    expected = cal.pixel_to_table(np.array([[-0.5, -0.5]]))[0]
    assert np.allclose(corner[:2], expected[:2], atol=1e-6)
    # And the chosen points sit over the table points of the action.
    left = cal.pixel_to_table(np.array([[100.0, 128.0]]))[0]
    assert np.allclose(viewer.chosen["left"].position[:2], left[:2], atol=1e-6)
    alpha, peaks = pn.image[..., 3], np.eye(64, dtype=bool)
    assert (alpha[peaks] > 200).all() and (alpha[~peaks] == 0).all()
    viewer.show_decision(cal, action=Action.from_array([100.0, 128, 156, 128]))
    assert not pn.visible  # a policy without a map hides the last one


def test_a_faint_spread_pn_map_shows_only_its_brightest_pixels(viewer: CellViewer,
                                                               cell: SimCell) -> None:
    # What an undertrained PN gives: values within a few hundredths, striped all over.
    rng = np.random.default_rng(0)
    faint = 0.56 + 0.01 * (np.arange(64)[:, None] % 2) + 0.002 * rng.random((64, 64))
    obs = cell.reset(5000, "I", "buckles")
    viewer.show_decision(obs.calibration, action=Action.from_array([100.0, 128, 156, 128]),
                         pn_map=faint)
    assert viewer._pn is not None
    assert (viewer._pn.image[..., 3] > 0).mean() <= 0.16


def _listening_addresses(port: int) -> set[str]:
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, _, hexport = local.partition(":")
            if state == "0A" and int(hexport, 16) == port:
                out.add(addr)
    return out


def test_the_viewer_listens_on_loopback_only(viewer: CellViewer) -> None:
    assert _listening_addresses(viewer.port) == {"0100007F"}  # 127.0.0.1, nothing else
    with socket.create_connection(("127.0.0.1", viewer.port), timeout=2):
        pass
    others = {ip for *_, (ip, *_) in socket.getaddrinfo(socket.gethostname(), None,
                                                         socket.AF_INET)} - {"127.0.0.1"}
    for ip in (ip for ip in others if not ip.startswith("127.")):  # its own addresses refuse
        with pytest.raises(OSError):
            socket.create_connection((ip, viewer.port), timeout=2).close()


def test_a_replay_hides_the_live_decision_and_live_comes_back_after(viewer: CellViewer,
                                                                     cell: SimCell) -> None:
    """During a replay the panel says what plays (not "Idle") and the live decision's
    candidates and PN map are not drawn over the replayed cloth; Back to live restores the
    live status and the latest decision, one made meanwhile included."""
    obs = cell.reset(5000, "I", "buckles")
    cal, c = obs.calibration, perceive(obs.image, full_area_px=cell.full_area_px).candidates
    viewer.show_status(job_id=3, kind="flatten", trial=41, step=0, coverage=0.5)
    viewer.show_decision(cal, action=Action.from_array([100.0, 128, 156, 128]),
                         candidates_px=(c.left, c.right), pn_map=np.eye(64))
    assert viewer._candidates is not None and viewer._candidates.visible
    assert viewer._pn is not None and viewer._pn.visible
    f0 = Frame.from_cell(cell)
    frames = [f0, dataclasses.replace(f0, t=f0.t + 30.0)]
    viewer.play([ReplayClip(frames, "trial 12 step 1")])
    viewer.set_paused(True)  # hold the replay on screen while we look
    try:
        assert viewer.replaying
        assert viewer.gui_status.content == "**Replaying** trial 12 step 1"
        assert not viewer._candidates.visible and not viewer._pn.visible
        # The worker goes on meanwhile: its status and decision are kept, not drawn.
        viewer.show_status(job_id=3, kind="flatten", trial=41, step=1, coverage=0.6)
        viewer.show_decision(cal, action=Action.from_array([90.0, 120, 160, 120]),
                             candidates_px=(c.left, c.right))
        assert viewer.gui_status.content.startswith("**Replaying**")
        assert not viewer._candidates.visible
        viewer.stop_replay()  # Back to live
        assert not viewer.replaying
        assert viewer.gui_status.content.startswith("**Job 3** flatten")
        assert "Trial 41 · step 1" in viewer.gui_status.content
        assert viewer._candidates.visible and not viewer._pn.visible  # the latest: no map
        left = cal.pixel_to_table(np.array([[90.0, 120.0]]))[0]
        assert np.allclose(viewer.chosen["left"].position[:2], left[:2], atol=1e-6)
        viewer.show_status(job_id=None)
        assert viewer.gui_status.content == "**Idle**: waiting for a job"
    finally:
        viewer.set_paused(False)


def _until(check: Callable[[], object], what: str) -> None:
    deadline = time.monotonic() + PATIENCE_S
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"waited {PATIENCE_S:.0f} s for {what}")
        time.sleep(0.002)


def test_a_replay_started_while_the_publisher_and_the_job_draw_says_replaying(
        cell: SimCell) -> None:
    """Issue 22: play() raced the publisher, which re-created the pull arrows under it ("Cannot
    assign to 'visible' on a removed ArrowsHandle"), and the job thread, whose status and
    decision landed over the replay's; the replay then ran under "Idle" and a still frame.
    Here the publisher ticks every 2 ms and the job thread draws without pause while replays
    start and stop: each start says Replaying, shows its own points and none of live's."""
    import threading

    obs = cell.reset(5000, "I", "buckles")
    cal, c = obs.calibration, perceive(obs.image, full_area_px=cell.full_area_px).candidates
    f0 = Frame.from_cell(cell)
    frames = [f0, dataclasses.replace(f0, t=f0.t + 60.0)]  # far longer than one iteration
    v = CellViewer(host="127.0.0.1", port=free_port(), fps=500.0)
    errors: list[BaseException] = []
    done = threading.Event()

    def job() -> None:  # what the worker's job thread does meanwhile
        n = 0
        while not done.is_set():
            n += 1
            try:
                v.show_status(job_id=3, kind="flatten", trial=41, step=n)
                v.show_decision(cal, action=Action.from_array([100.0, 128, 156, 128]),
                                candidates_px=(c.left, c.right), pn_map=np.eye(64))
            except BaseException as e:  # noqa: BLE001  # reported by the test thread
                errors.append(e)
                return
            time.sleep(0.001)

    v.show_decision(cal, action=Action.from_array([100.0, 128, 156, 128]),
                    candidates_px=(c.left, c.right), pn_map=np.eye(64))
    def banner_says(label: str) -> Callable[[], bool]:
        return lambda: label in v.gui_replay.content

    def points_shown(points: np.ndarray) -> Callable[[], bool]:
        return lambda: (v._pull is not None and v._pull.visible and v.chosen["left"].visible
                        and np.allclose(v.chosen["left"].position[:2], points[0, :2], atol=1e-6))

    thread = threading.Thread(target=job, daemon=True)
    thread.start()
    try:
        for i in range(20):
            label = f"trial 7 step {i}"
            points = np.array([[-0.05 - 0.001 * i, 0.02, 0.0], [0.05, 0.02, 0.0]])
            v.play([ReplayClip(frames, label, points)])
            assert v.replaying
            assert v.gui_status.content == f"**Replaying** {label}"
            assert v._candidates is not None and not v._candidates.visible
            assert v._pn is not None and not v._pn.visible
            # The publisher plays it: its banner, and its own chosen points and pulls.
            _until(banner_says(label), f"the banner of {label}")
            _until(points_shown(points), f"the points of {label}")
            assert v.gui_status.content == f"**Replaying** {label}"  # the job did not write
            assert not v._candidates.visible and not v._pn.visible  # over the replay
            assert not errors, errors
            v.stop_replay()  # Back to live: the job's status and decision again
            assert not v.replaying and v.gui_status.content.startswith("**Job 3** flatten")
            assert v._candidates.visible and v._pn.visible
        assert not errors, errors
    finally:
        done.set()
        thread.join(timeout=PATIENCE_S)
        v.close()
