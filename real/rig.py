"""TEST EQUIPMENT, not a driver: the paper's cell on 127.0.0.1, every device emulated over its
own wire protocol and all of them driven by one MuJoCo twin.

- two RC8 controllers over b-CAP (real/denso/emulator.py), whose robots are the twin's VS-087
  arms: a streamed slave-mode target poses that arm and, once every streaming arm has sent
  its target for the period, the physics advance one control period (lock-step: the twin may
  run slower than real time without the controller's watchdog, measured from each reply,
  tripping); a blocking joint move poses the arm at once (the simulated cell's free-space
  moves take no simulated time either);
- two ATI sensors over RDT (real/ati/emulator.py), each streaming its pad's force and torque
  as the simulator computes them, turned into the sensor's (flange) frame;
- the Basler camera through pylon's own emulator, served the twin's top-camera renders
  (real/basler_emulator.py): a frame after every settle and every laid cloth;
- an operator: a line of JSON on a TCP port, ``{"lay": {"seed": 5, "fabric": "I", "tier":
  "buckles", "shape": "square"}}``, lays that seeded cloth on the table and answers
  ``{"ok": true}`` once its frame is written (what a person does between trials; the real
  cell's reset asks for it when FLATCELL_REAL_OPERATOR names the port).

What the twin adds that no wire carries: the pads' grip (the simulator ties the cloth to a pad
that presses it with ``GRIP_FORCE_N`` or comes down to ``GRIP_HEIGHT_M`` above the table, and
lets go when the pad lifts ``RELEASE_LIFT_M``: a soft pad's friction, which the simulated cell
models the same way when its controller says grip), and
the settle after an operation (when an arm goes home after streaming, the cloth settles as the
simulated cell's does before the frame is written).

    python -m real.rig --folder data/rig      # writes data/rig/rig.json: ports and files

`rig_settings(rig_json, data_dir)` gives the FLATCELL_* settings of a real cell on it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatcell.control import SIDES
from flatcell.robots.vs087 import TCP_OFFSET
from real.ati.emulator import RdtEmulator
from real.basler_emulator import write_image
from real.denso.emulator import BcapEmulator
from sim.cell import SimCell
from sim.dual_arm import SimDualArm

GRIP_FORCE_N = 2.5  # a pad pressing this hard holds the cloth (the controller presses to 3 N)
GRIP_HEIGHT_M = 0.003  # a pad this low holds the cloth under it against the table (its
#                        controller's floor is 2.5 mm: a soft pad there squeezes thin cloth)
RELEASE_LIFT_M = 0.004  # a gripped pad that rises this far above its grip lets go
STREAM_IDLE_S = 0.2  # an arm that sent no target for this long no longer streams
BARRIER_S = 0.05  # how long a period waits for the other streaming arm's target
COUNTS = 1_000_000.0  # the emulated sensors' counts per N and per N·m
RDT_RATE_HZ = 500.0  # the emulated sensors' stream (an Axia80 streams up to 7.9 kHz)
# The emulated controllers' slave-mode watchdog. The emulator's default is 3 periods (24 ms),
# and its own tests hold the driver to that; the rig shares two cores between the twin, four
# device servers and the cell's code, where a thread can wait longer than that for the CPU
# (254 ms once, with six test processes on two cores: the limit was 250 ms then).
WATCHDOG_S = 1.0


@dataclass
class _Request:
    kind: str  # command | move | lay | wrench
    side: str = ""
    q: np.ndarray | None = None
    args: dict[str, Any] = field(default_factory=dict)
    done: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None


class Twin:
    """The MuJoCo cell behind every emulated device. One thread (``run``) owns the simulator
    and its renderer; the devices' threads hand it requests and wait."""

    def __init__(self, frames: Path, fabric: str = "I", *, library: Path | None = None,
                 period_s: float = 0.008) -> None:
        self.frames = frames
        self.period_s = period_s
        # The simulator and its EGL renderer are made, used and closed in `run`'s thread: an
        # EGL context belongs to the thread that made it.
        self._make = lambda: SimCell(fabric, library=library)
        self.ready = threading.Event()
        self._failed: BaseException | None = None
        self.q: dict[str, np.ndarray] = {}
        self.cell: SimCell  # made in run()
        self.arms: SimDualArm
        self.steps_per_period = 1
        self._requests: queue.Queue[_Request] = queue.Queue()
        self._pending: dict[str, _Request] = {}  # this period's streamed targets
        self._last_stream: dict[str, float] = {}
        self._streamed = False  # since the last settle
        self._gripped: dict[str, float | None] = {s: None for s in SIDES}  # grip height
        # What each wrist sensor reads now: its own (flange) frame, about its origin. Computed
        # in the simulator's thread (Pinocchio's data is not shared), read by the sensors'.
        self._sensed = {s: np.zeros(6) for s in SIDES}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.closed = threading.Event()
        self.frame_count = 0
        self.periods = 0

    # ---- what the devices call (any thread) ---------------------------------------------
    def joints(self, side: str) -> np.ndarray:
        with self._lock:
            return self.q[side].copy()

    def request(self, kind: str, side: str = "", q: np.ndarray | None = None,
                timeout_s: float = 600.0, **args: Any) -> None:
        req = _Request(kind, side, None if q is None else np.asarray(q, dtype=float).copy(),
                       args)
        self._requests.put(req)
        if not req.done.wait(timeout_s):
            raise TimeoutError(f"the twin did not answer a {kind} request in {timeout_s} s")
        if req.error is not None:
            raise req.error

    def sensor_wrench(self, side: str) -> np.ndarray:
        """What the side's wrist sensor reads now, in its own (flange) frame, about its origin."""
        with self._lock:
            return self._sensed[side].copy()

    def _sense(self, side: str, w: np.ndarray) -> None:
        """The pad's wrench (table frame, about the pad face) as the sensor behind it reads it:
        in the flange's axes, about a point TCP_OFFSET behind the face along the tool z."""
        r = np.array(self.arms.kin.tcp_pose(side, self.q[side]).rotation)  # R(table ← tool)
        f, tau_pad = w[:3], w[3:]
        tau_sensor = tau_pad + np.cross(r @ np.array([0.0, 0.0, TCP_OFFSET]), f)
        with self._lock:
            self._sensed[side] = np.concatenate([r.T @ f, r.T @ tau_sensor])

    # ---- the simulator's thread ---------------------------------------------------------
    def start(self) -> None:
        threading.Thread(target=self.run, daemon=True, name="rig-physics").start()
        if not self.ready.wait(600) or self._failed is not None:
            raise RuntimeError(f"the twin did not start: {self._failed}")

    def run(self) -> None:
        try:
            self.cell = self._make()
            self.arms = self.cell.arms
            self.q = {s: self.arms.q_home[s].copy() for s in SIDES}
            self.steps_per_period = max(1, int(round(self.period_s
                                                     / self.cell.model.opt.timestep)))
        except BaseException as exc:  # noqa: BLE001 - told to start()
            self._failed = exc
            self.ready.set()
            return
        self.ready.set()
        try:
            self._serve()
        finally:
            self.cell.close()
            self.closed.set()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                req = self._requests.get(timeout=BARRIER_S)
            except queue.Empty:
                if self._pending:
                    self._advance()  # the other arm did not stream this period
                continue
            try:
                if req.kind == "command":
                    self._pending[req.side] = req
                    self._last_stream[req.side] = time.monotonic()
                    if set(self._pending) >= self._streaming():
                        self._advance()
                    continue  # answered when the period is stepped
                if req.kind == "move":
                    self._move(req.side, req.q)
                elif req.kind == "lay":
                    self._lay(**req.args)
                else:
                    raise ValueError(f"unknown twin request {req.kind!r}")
            except BaseException as exc:  # noqa: BLE001 - handed to the device that asked
                req.error = exc
            req.done.set()
        for req in self._pending.values():
            req.done.set()

    def close(self) -> None:
        self._stop.set()

    def _streaming(self) -> set[str]:
        now = time.monotonic()
        return {s for s, t in self._last_stream.items() if now - t < STREAM_IDLE_S}

    def _pose(self, side: str, q: np.ndarray) -> None:
        """The arm at ``q``: its links, and its pad at the tool point, facing down."""
        self.arms.pose_arm(side, q)
        tcp = self.arms.kin.tcp_pose(side, q)
        mid = self.cell.index.mocap[f"{side}_pad"]
        self.cell.data.mocap_pos[mid] = np.array(tcp.translation)
        self.cell.data.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
        with self._lock:
            self.q[side] = q.copy()

    def _advance(self) -> None:
        """One control period: the streamed targets, the physics, the grips, the wrenches."""
        pending, self._pending = self._pending, {}
        try:
            for side, req in pending.items():
                assert req.q is not None
                self._pose(side, req.q)
            self.cell.step(self.steps_per_period)
            self._streamed = True
            self.periods += 1
            self._grips()
        except BaseException as exc:  # noqa: BLE001 - every arm waiting on it hears it
            for req in pending.values():
                req.error = exc
        for req in pending.values():
            req.done.set()

    def _grips(self) -> None:
        """A soft pad holds what it presses and lets go as it lifts (the twin's grip model)."""
        for side in SIDES:
            w = self.arms.wrench(side)
            z = float(self.arms.tool_position(side)[2])
            grip_z = self._gripped[side]
            if grip_z is None and (w[2] >= GRIP_FORCE_N or z <= GRIP_HEIGHT_M):
                self.arms.grip(side)
                self._gripped[side] = z
            elif grip_z is not None and z > grip_z + RELEASE_LIFT_M:
                self.arms.release(side)
                self._gripped[side] = None
                w = self.arms.wrench(side)
            self._sense(side, w)

    def _move(self, side: str, q: np.ndarray | None) -> None:
        assert q is not None
        self._pending.pop(side, None)
        self._last_stream.pop(side, None)
        if self._gripped[side] is not None:
            self.arms.release(side)
            self._gripped[side] = None
        self._pose(side, q)
        self.cell.forward()
        self._sense(side, self.arms.wrench(side))
        if self._streamed and not self._streaming():
            # An operation ended (the arms go home): the cloth settles as the simulated
            # cell's does, then the camera's frame of it.
            self.cell.settle(self.cell.op.settle_min_s, self.cell.op.settle_max_s)
            self._streamed = False
            self._shoot()

    def _lay(self, seed: int, fabric: str = "I", tier: str = "buckles",
             shape: str = "square") -> None:
        self.cell.reset(int(seed), str(fabric), str(tier), shape=str(shape))
        for side in SIDES:
            self._gripped[side] = None
            self._pose(side, self.q[side])
        self.cell.forward()
        for side in SIDES:
            self._sense(side, self.arms.wrench(side))
        self._streamed = False
        self._shoot()

    def _shoot(self) -> None:
        write_image(self.frames / f"{self.frame_count:06d}.png", self.cell.render())
        self.frame_count += 1


class TwinRobot:
    """One arm of the twin as an emulated controller's robot (real/denso/emulator.py)."""

    def __init__(self, twin: Twin, side: str) -> None:
        self.twin, self.side = twin, side
        self.motor_on = False

    def joints(self) -> np.ndarray:
        return self.twin.joints(self.side)

    def command(self, q: np.ndarray) -> None:
        self.twin.request("command", self.side, q)

    def move(self, q: np.ndarray) -> None:
        self.twin.request("move", self.side, q)

    def motor(self, on: bool) -> None:
        self.motor_on = bool(on)

    def stop(self) -> None:
        return None  # moves are instantaneous; streamed targets stop coming


class Operator:
    """The person between trials, on a TCP port: lays the seeded cloth it is asked for."""

    def __init__(self, twin: Twin, port: int = 0) -> None:
        self.twin = twin
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(4)
        self.sock.settimeout(0.2)
        self.port = int(self.sock.getsockname()[1])
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True, name="rig-operator")

    def start(self) -> None:
        self.thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._handle, args=(conn,), daemon=True).start()

    def _handle(self, conn: socket.socket) -> None:
        conn.settimeout(600)
        with conn, conn.makefile("rwb") as f:
            for _ in range(10_000):  # bounded: one connection, many trials
                line = f.readline(4096)
                if not line:
                    return
                try:
                    ask = json.loads(line)
                    lay = ask["lay"]
                    self.twin.request("lay", seed=int(lay["seed"]),
                                      fabric=str(lay.get("fabric", "I")),
                                      tier=str(lay.get("tier", "buckles")),
                                      shape=str(lay.get("shape", "square")))
                    answer: dict[str, Any] = {"ok": True}
                except Exception as exc:  # noqa: BLE001 - told to the asker, in words
                    answer = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
                f.write(json.dumps(answer).encode() + b"\n")
                f.flush()

    def close(self) -> None:
        self._stop.set()
        self.sock.close()


class Rig:
    """Every device of the cell, emulated and started; ``describe()`` is what rig.json holds."""

    def __init__(self, folder: Path, *, fabric: str = "I", library: Path | None = None,
                 rdt_rate_hz: float = RDT_RATE_HZ, watchdog_s: float = WATCHDOG_S) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.twin = Twin(folder / "frames", fabric, library=library)
        self.controllers = {s: BcapEmulator(TwinRobot(self.twin, s), watchdog_s=watchdog_s)
                            for s in SIDES}
        self.sensors = {s: RdtEmulator(self._wrench_fn(s), rate_hz=rdt_rate_hz,
                                       counts_per_force=COUNTS, counts_per_torque=COUNTS)
                        for s in SIDES}
        self.operator = Operator(self.twin)
        self.calibration = folder / "calibration.json"

    def _wrench_fn(self, side: str) -> Callable[[float], np.ndarray]:
        return lambda _t: self.twin.sensor_wrench(side)

    def start(self, seed: int = 0) -> dict[str, Any]:
        self.twin.start()
        self.twin.cell.calibration.save(self.calibration)  # the camera's true calibration
        for emulator in self.controllers.values():
            emulator.start()
        for sensor in self.sensors.values():
            sensor.start()
        self.operator.start()
        self.twin.request("lay", seed=seed)
        return self.describe()

    def describe(self) -> dict[str, Any]:
        return {"bcap": {s: e.port for s, e in self.controllers.items()},
                "rdt": {s: e.port for s, e in self.sensors.items()},
                "operator": self.operator.port, "frames": str(self.twin.frames),
                "calibration": str(self.calibration), "counts_per_unit": COUNTS,
                "rdt_rate_hz": self.sensors["left"].rate_hz, "tcp_offset_m": TCP_OFFSET,
                "full_area_px": self.twin.cell.full_area_px}

    def close(self) -> None:
        self.operator.close()
        for sensor in self.sensors.values():
            sensor.close()
        for emulator in self.controllers.values():
            emulator.close()
        self.twin.close()
        self.twin.closed.wait(30)


@contextlib.contextmanager
def rig_process(folder: Path, *, env: dict[str, str] | None = None,
                library: Path | None = None, start_timeout_s: float = 300.0
                ) -> Iterator[tuple[subprocess.Popen[bytes], dict[str, Any]]]:
    """`python -m real.rig` as its own process (its output in ``folder``/rig.log), once its
    rig.json is written; yields the process and what rig.json holds, and ends it after.
    ``library``: the twin's simulator state library (``--library``)."""
    folder.mkdir(parents=True, exist_ok=True)
    log_path = folder / "rig.log"
    args = [sys.executable, "-m", "real.rig", "--folder", str(folder)]
    if library is not None:
        args += ["--library", str(library)]
    with log_path.open("wb") as log:
        proc = subprocess.Popen(args, env=env, stdout=log, stderr=log)
        try:
            deadline = time.monotonic() + start_timeout_s
            while not (folder / "rig.json").exists():
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the rig did not start: {log_path.read_text()[-3000:]}")
                time.sleep(0.1)
            yield proc, json.loads((folder / "rig.json").read_text())
        finally:
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=60)


def rig_settings(rig: dict[str, Any]) -> dict[str, str]:
    """The FLATCELL_* environment of a real cell on the rig (and PYLON_CAMEMU for its camera)."""
    return {
        "FLATCELL_CELL": "real", "FLATCELL_REAL_ARMS": "real.denso:arms",
        "FLATCELL_DENSO_LEFT_PORT": str(rig["bcap"]["left"]),
        "FLATCELL_DENSO_RIGHT_PORT": str(rig["bcap"]["right"]),
        "FLATCELL_ATI_LEFT": f"127.0.0.1:{rig['rdt']['left']}",
        "FLATCELL_ATI_RIGHT": f"127.0.0.1:{rig['rdt']['right']}",
        "FLATCELL_ATI_COUNTS_PER_FORCE": str(rig["counts_per_unit"]),
        "FLATCELL_ATI_COUNTS_PER_TORQUE": str(rig["counts_per_unit"]),
        "FLATCELL_ATI_PAD_MASS_KG": "0", "FLATCELL_ATI_PAD_COM_M": "[0,0,0]",
        "FLATCELL_ATI_PAD_OFFSET_M": f"[0,0,{rig['tcp_offset_m']}]",
        "FLATCELL_ATI_RATE_HZ": str(rig["rdt_rate_hz"]),
        # Two shared cores: a sensor thread may be starved for tens of milliseconds.
        "FLATCELL_ATI_STALE_MS": "1000",
        "PYLON_CAMEMU": "1", "FLATCELL_REAL_CAMERA": "basler:0",
        "FLATCELL_REAL_CAMERA_EMULATOR_FRAMES": rig["frames"],
        "FLATCELL_REAL_CALIBRATION": rig["calibration"],
        # The flat cloth's area, measured on the twin as `flatcell calibrate` would on a cell.
        "FLATCELL_FULL_AREA_PX": str(rig["full_area_px"]),
        "FLATCELL_REAL_OPERATOR": f"127.0.0.1:{rig['operator']}",
        "FLATCELL_REAL_SETTLE_S": "0.05",  # the twin settles the cloth before its frame
        # The twin may step slower than real time: the stream's own missed-period stop would
        # end every pull; the emulated controller's watchdog (from each reply) still runs.
        "FLATCELL_DENSO_SERVO_MISSED_LIMIT": "0",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--folder", type=Path, required=True)
    parser.add_argument("--fabric", default="I")
    parser.add_argument("--library", type=Path, default=None)
    args = parser.parse_args()
    rig = Rig(args.folder, fabric=args.fabric, library=args.library)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    info = rig.start()
    out = args.folder / "rig.json"
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(info, indent=1))
    tmp.replace(out)
    print(json.dumps(info), flush=True)
    try:
        done.wait()
    finally:
        rig.close()


if __name__ == "__main__":
    main()
