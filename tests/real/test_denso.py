"""The RC8 arm driver over TCP against the emulated controller (test equipment, on 127.0.0.1):
a session, blocking moves, slave-mode streaming, the watchdog, a controller that dies mid-
stream, the emulator's own robustness, and two arms under the press-and-pull controller.

Timing: nothing here asserts a speed (that is `flatcell bench servo`'s job). Where a test needs
the stream to run undisturbed on a busy machine it widens the watchdog and the client's missed-
period limit; the tests of those limits make the gap happen on purpose, far past them.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from flatcell.config import Settings
from flatcell.control import SIDES, DualArm, PressPull, PressPullConfig, Unreachable
from flatcell.control.safety import SafeDualArm, Stopped
from real.cell import load_factory
from real.denso import build
from real.denso.arm import Rc8Arm, ServoError
from real.denso.bcap import BcapHresultError, decode_packet, encode_packet
from real.denso.dual_arm import DensoDualArm
from real.denso.emulator import BcapEmulator, EmulatedRobot, KinematicRobot
from real.denso.kinematics import Vs087Kinematics, parse_base_pose, parse_joints_deg

PATIENCE_S = 10.0  # bounds "it ends": far above any machine's need
CALM = {"watchdog_s": 1.0}  # an emulator whose watchdog a loaded test machine cannot trip
HOME_DEG = "0,-31.4904,47.8701,0,-106.3794,0"


@pytest.fixture
def emulator() -> Iterator[BcapEmulator]:
    emu = BcapEmulator(KinematicRobot(parse_joints_deg(HOME_DEG)), **CALM)
    emu.start()
    yield emu
    emu.close()


def arm_for(emu: BcapEmulator, **kw: object) -> Rc8Arm:
    options: dict = {"timeout_s": 2.0, "missed_limit": 0, "name": "left"}
    options.update(kw)
    return Rc8Arm("127.0.0.1", emu.port, **options)


class StallProxy:
    """A TCP relay between client and controller whose client→controller direction can be
    held: the network stalling for a while."""

    def __init__(self, port: int) -> None:
        self.upstream = port
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = self.listener.getsockname()[1]
        self.flowing = threading.Event()
        self.flowing.set()
        self.socks: list[socket.socket] = []
        self.threads = [threading.Thread(target=self._run, daemon=True)]
        self.threads[0].start()

    def _pump(self, src: socket.socket, dst: socket.socket, held: bool) -> None:
        while True:
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                return
            if held:
                self.flowing.wait(PATIENCE_S)
            try:
                dst.sendall(data)
            except OSError:
                return

    def _run(self) -> None:
        try:
            client, _ = self.listener.accept()
        except OSError:
            return
        server = socket.create_connection(("127.0.0.1", self.upstream))
        self.socks += [client, server]
        for src, dst, held in ((client, server, True), (server, client, False)):
            t = threading.Thread(target=self._pump, args=(src, dst, held), daemon=True)
            t.start()
            self.threads.append(t)

    def close(self) -> None:
        self.flowing.set()
        self.listener.close()
        for s in self.socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)  # wakes the pumps' recv
            s.close()
        for t in self.threads:
            t.join(timeout=PATIENCE_S)


# ---- one arm ------------------------------------------------------------------------------
def test_a_session_moves_and_reads_back_the_joints(emulator: BcapEmulator) -> None:
    arm = arm_for(emulator)
    arm.connect()
    try:
        assert emulator.motor_on and emulator.arm_holder is not None
        np.testing.assert_allclose(arm.joints(), parse_joints_deg(HOME_DEG), atol=1e-9)
        q = np.radians([10.0, -20.0, 40.0, 5.0, -60.0, 15.0])
        arm.move_joints(q)
        np.testing.assert_allclose(arm.joints(), q, atol=1e-9)
        np.testing.assert_allclose(emulator.robot.joints(), q, atol=1e-9)
        with pytest.raises(BcapHresultError, match="outside"):
            arm.move_joints(np.radians([200.0, 0, 0, 0, 0, 0]))  # J1's limit is ±170°
    finally:
        arm.close()
    assert not emulator.motor_on and emulator.arm_holder is None
    assert list(emulator.calls)[-5:] == ["Robot_Execute('Motor')", "Robot_Execute('GiveArm')",
                                         "Robot_Release", "Controller_Disconnect",
                                         "Service_Stop"]


def test_a_blocking_move_longer_than_the_timeout_lives_on_keep_alives() -> None:
    with BcapEmulator(KinematicRobot(move_speed_rad_s=1.0), **CALM) as emu:
        arm = Rc8Arm("127.0.0.1", emu.port, timeout_s=0.5, missed_limit=0)  # WDT=400 ms
        arm.connect()
        try:
            q = np.radians([0.0, 0.0, 60.0, 0.0, 0.0, 0.0])  # 1.05 rad at 1 rad/s: > 0.5 s
            arm.move_joints(q)
            np.testing.assert_allclose(arm.joints(), q, atol=1e-9)
        finally:
            arm.close()


def test_slave_mode_streams_for_a_second_and_the_joints_follow(emulator: BcapEmulator) -> None:
    arm = arm_for(emulator)
    arm.connect()
    try:
        q0 = arm.joints()
        arm.start_servo()
        assert emulator.slave_mode == 0x102
        n = int(round(1.0 / arm.period_s))  # one second of periods
        for k in range(1, n + 1):
            target = q0 + np.radians([0.02 * k, -0.01 * k, 0.01 * k, 0.0, 0.01 * k, 0.03 * k])
            arm.set_target(target)
            arm.wait_periods(1)
        arm.wait_periods(2)  # the last target has gone out and come back
        np.testing.assert_allclose(arm.joints(), target, atol=1e-9)
        np.testing.assert_allclose(emulator.robot.joints(), target, atol=1e-9)
        # The wire carried degrees, J1..J8, the VS-087's J7 and J8 zero.
        assert len(emulator.last_slave_values) == 8
        np.testing.assert_allclose(emulator.last_slave_values[:6], np.degrees(target))
        assert emulator.last_slave_values[6:] == [0.0, 0.0]
        arm.stop_servo()
        assert emulator.slave_mode == 0 and not emulator.errors
        stats = arm.stats.summary()
        assert stats["sent"] >= n + 2 and stats["sent"] == emulator.slave_moves
        assert stats["interval_p50_s"] is not None and stats["round_trip_p99_s"] is not None
    finally:
        arm.close()


def test_the_watchdog_stops_the_arm_and_the_next_call_says_why(emulator: BcapEmulator) -> None:
    emulator.watchdog_s = 0.024  # three 8 ms periods, as an RC8 holds it
    proxy = StallProxy(emulator.port)
    arm = Rc8Arm("127.0.0.1", proxy.port, timeout_s=2.0, missed_limit=0, name="left")
    try:
        arm.connect()
        arm.start_servo()
        arm.wait_periods(3)
        proxy.flowing.clear()  # the network stalls: no slvMove reaches the controller
        deadline = time.perf_counter() + PATIENCE_S
        while not emulator.in_error and time.perf_counter() < deadline:
            time.sleep(0.01)
        assert emulator.watchdog_trips == 1 and not emulator.motor_on
        assert emulator.slave_mode == 0
        proxy.flowing.set()
        with pytest.raises(ServoError, match="watchdog") as info:
            for _ in range(int(PATIENCE_S / arm.period_s)):
                arm.wait_periods(1)
        assert "slvMove refused" in str(info.value) and "left arm" in str(info.value)
        with pytest.raises(ServoError, match="watchdog"):  # and again, until dealt with
            arm.set_target(arm.target if arm.target is not None else np.zeros(6))
        assert not arm.streaming
        # The controller says so too, and refuses to move until its error is cleared.
        assert any("watchdog" in message for _, message in arm.errors())
        arm.clear_error()
        arm.motor(True)
        arm.start_servo()
        arm.wait_periods(2)
        arm.stop_servo()
    finally:
        arm.close()
        proxy.close()


def test_a_slow_robot_does_not_trip_the_watchdog_but_the_client_counts_its_missed_periods() \
        -> None:
    class SlowRobot(KinematicRobot):
        def command(self, q: np.ndarray) -> None:
            time.sleep(0.03)  # a simulator stepping: longer than the 24 ms watchdog
            super().command(q)

    with BcapEmulator(SlowRobot(), watchdog_s=0.024) as emu:
        arm = Rc8Arm("127.0.0.1", emu.port, timeout_s=2.0, missed_limit=0)
        arm.connect()
        try:
            arm.start_servo()
            arm.wait_periods(10)
            assert not emu.errors  # measured from the reply, the gaps are the client's: short
            assert arm.stats.missed >= 10  # 30 ms per round trip: most 8 ms periods go unsent
            arm.stop_servo()
        finally:
            arm.close()
        # With the default limit the driver stops its own stream, and says why.
        arm = Rc8Arm("127.0.0.1", emu.port, timeout_s=2.0)
        arm.connect()
        try:
            arm.start_servo()
            with pytest.raises(ServoError, match=r"consecutive periods .* missed"):
                for _ in range(int(PATIENCE_S / arm.period_s)):
                    arm.wait_periods(1)
        finally:
            arm.close()


def test_a_controller_killed_mid_stream_is_a_clear_error_not_a_hang() -> None:
    emu = BcapEmulator(KinematicRobot(), **CALM)
    emu.start()
    arm = Rc8Arm("127.0.0.1", emu.port, timeout_s=1.0, missed_limit=0)
    try:
        arm.connect()
        arm.start_servo()
        arm.wait_periods(5)
        emu.close()  # every socket closes, the listener too
        t0 = time.perf_counter()
        with pytest.raises(ServoError, match="lost the controller mid-stream"):
            for _ in range(int(PATIENCE_S / arm.period_s)):
                arm.wait_periods(1)
        assert time.perf_counter() - t0 < PATIENCE_S
        with pytest.raises(ServoError, match="lost"):
            arm.joints()
    finally:
        arm.close()  # never hangs on a dead link
        emu.close()


def test_after_a_dropped_link_reconnect_resumes(emulator: BcapEmulator) -> None:
    arm = arm_for(emulator)
    try:
        arm.connect()
        arm.start_servo()
        arm.wait_periods(3)
        emulator.drop_connections()  # a cable pulled; the controller lives on
        # A short watchdog only from the drop on: no slvMove can come now, so it trips, and a
        # stall of a loaded machine before the drop (750 ms was seen) cannot trip it first.
        emulator.watchdog_s = 0.024
        with pytest.raises(ServoError, match="lost the controller"):
            for _ in range(int(PATIENCE_S / arm.period_s)):
                arm.wait_periods(1)
        deadline = time.perf_counter() + PATIENCE_S
        while not emulator.in_error and time.perf_counter() < deadline:
            time.sleep(0.01)
        assert emulator.watchdog_trips == 1  # targets stopped coming: the arm was stopped
        emulator.watchdog_s = CALM["watchdog_s"]
        arm.reconnect(clear_errors=True)
        arm.start_servo()
        arm.wait_periods(3)
        arm.stop_servo()
    finally:
        arm.close()


# ---- the emulator as test equipment -------------------------------------------------------
def _exchange(port: int, data: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=PATIENCE_S) as s:
        s.sendall(data)
        chunks = []
        while True:
            try:
                chunk = s.recv(65536)
            except (TimeoutError, ConnectionResetError):
                break
            if not chunk:
                break
            chunks.append(chunk)
            got = b"".join(chunks)
            if len(got) >= 5 and len(got) >= struct.unpack("<I", got[1:5])[0]:
                break
        return b"".join(chunks)


def test_the_emulator_answers_malformed_input_and_lives_on(emulator: BcapEmulator) -> None:
    assert _exchange(emulator.port, b"GET / HTTP/1.1\r\n\r\n") == b""  # closed, no frame
    assert _exchange(emulator.port, b"\x01" + struct.pack("<I", 1 << 30)) == b""  # too long
    # A frame whose argument lies about its length: an E_INVALIDPACKET reply, its serial.
    bad = encode_packet(7, 64, [1, "CurJnt"])
    bad = bad[:15] + struct.pack("<I", 999) + bad[19:]
    reply = decode_packet(_exchange(emulator.port, bad))
    assert reply.serial == 7 and reply.code & 0xFFFFFFFF == 0x80010000
    # A function outside the subset, before ServiceStart: refused, not a crash.
    assert decode_packet(_exchange(emulator.port, encode_packet(3, 130, []))).code < 0
    assert decode_packet(_exchange(emulator.port, encode_packet(4, 1, [",WDT=5"]))).code < 0
    arm = arm_for(emulator)  # and it still serves a session
    arm.connect()
    arm.close()


def test_the_emulator_refuses_what_an_rc8_would(emulator: BcapEmulator) -> None:
    arm = arm_for(emulator)
    arm.connect(motor=False)
    try:
        with pytest.raises(BcapHresultError, match="motor is off"):
            arm.start_servo()
        arm.motor(True)
        assert arm.h_robot is not None
        with pytest.raises(BcapHresultError, match="Robot_Execute\\('slvMove'\\)") as info:
            arm.client.robot_execute(arm.h_robot, "slvMove", [0.0] * 8)
        assert arm.describe(info.value) == "slvMove outside slave mode"  # the controller's words
        other = arm_for(emulator, name="right")
        other.client.connect()
        other.client.service_start("")
        h = other.client.controller_connect("", "CaoProv.DENSO.VRC")
        r = other.client.controller_getrobot(h, "Arm")
        with pytest.raises(BcapHresultError, match="Robot_Execute\\('TakeArm'\\)"):
            other.client.robot_execute(r, "TakeArm", [0, 0])  # one link holds the arm
        other.client.close()
        with pytest.raises(BcapHresultError):
            arm.client.controller_connect("", "CaoProv.Nobody")
    finally:
        arm.close()


def test_the_kinematic_robot_is_an_emulated_robot() -> None:
    assert isinstance(KinematicRobot(), EmulatedRobot)


# ---- two arms -----------------------------------------------------------------------------
class ConstantSensor:
    """A ForceSensor whose pad feels a constant force (N) in the table frame: pressing down
    and pulled inwards, past the controller's press and internal-force thresholds."""

    def __init__(self, force: tuple[float, float, float]) -> None:
        self.force = np.array(force)
        self.tares = 0
        self.rotations: list[np.ndarray] = []

    def tare(self) -> None:
        self.tares += 1

    def wrench(self, rotation: np.ndarray) -> np.ndarray:
        self.rotations.append(rotation)
        return np.concatenate([self.force, np.zeros(3)])

    def close(self) -> None:
        return None


@pytest.fixture
def two_emulators() -> Iterator[dict[str, BcapEmulator]]:
    home = parse_joints_deg(HOME_DEG)
    emus = {side: BcapEmulator(KinematicRobot(home), **CALM) for side in SIDES}
    for emu in emus.values():
        emu.start()
    yield emus
    for emu in emus.values():
        emu.close()


def settings_for(emus: dict[str, BcapEmulator]) -> Settings:
    return Settings(_env_file=None, denso_left_port=emus["left"].port,  # type: ignore[call-arg]
                    denso_right_port=emus["right"].port, denso_servo_missed_limit=0)


def test_press_and_pull_runs_on_two_rc8_arms_over_b_cap(
        two_emulators: dict[str, BcapEmulator]) -> None:
    sensors = {"left": ConstantSensor((3.0, 0.0, 3.5)), "right": ConstantSensor((-3.0, 0.0, 3.5))}
    arms = build(settings_for(two_emulators), sensors)
    arms.connect()
    try:
        assert isinstance(arms, DualArm)
        phases: list[str] = []
        controller = PressPull(arms, PressPullConfig(), on_phase=phases.append)
        points = np.array([[-0.15, 0.02, 0.0], [0.15, -0.02, 0.0]])
        result = controller.run(points)
        assert phases == ["start", "press", "pull", "release"]
        assert result.stop_reason == "force" and result.peak_force_n >= 2.5
        for side, sensor in sensors.items():
            assert sensor.tares == 1  # after the travel, before the press
            assert sensor.rotations  # the wrench was read with the pad's rotation ...
            r = sensor.rotations[-1]
            np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
            assert r[2, 2] < -0.999  # ... the flange's z straight down
            emu = two_emulators[side]
            assert emu.slave_moves > 5 and not emu.errors and emu.slave_mode == 0
            # Home again, where the settings put it.
            np.testing.assert_allclose(arms.joint_positions(side), parse_joints_deg(HOME_DEG),
                                       atol=1e-9)
        calls = list(two_emulators["left"].calls)
        assert "Robot_Move" in calls and "Robot_Execute('slvMove')" in calls
    finally:
        arms.close()


def test_travel_puts_each_pad_where_asked_pointing_down(
        two_emulators: dict[str, BcapEmulator]) -> None:
    arms = build(settings_for(two_emulators))
    arms.connect()
    try:
        targets = {"left": np.array([-0.2, 0.05, 0.03]), "right": np.array([0.25, -0.1, 0.05])}
        arms.travel(targets)
        for side, p in targets.items():
            np.testing.assert_allclose(arms.tool_position(side), p, atol=2e-4)
        arms.servo({"left": targets["left"] - [0, 0, 0.01]})
        arms.tick(3)
        np.testing.assert_allclose(arms.tool_position("left"), targets["left"] - [0, 0, 0.01],
                                   atol=2e-4)
        with pytest.raises(RuntimeError, match=r"no force sensor.*FLATCELL_ATI_LEFT"):
            arms.wrench("left")
        with pytest.raises(Unreachable, match="right arm"):
            arms.travel({"right": np.array([3.0, 0.0, 0.0])})
        assert arms.surface_height(np.zeros(2)) is None
    finally:
        arms.close()


def test_a_stop_after_the_safety_check_ends_the_command_stopped_not_refused(
        two_emulators: dict[str, BcapEmulator], monkeypatch: pytest.MonkeyPatch) -> None:
    """A person's stop comes from another thread. When it lands after the safety layer let a
    target through and before the driver takes it, the halted driver refuses the target; the
    command still ends with the stop (the operation's `stopped`), not the driver's refusal.
    (Seen once in 20 runs of the rig's stop test under load, as a ServoError out of a pull.)"""
    arms = build(settings_for(two_emulators))
    arms.connect()
    safe = SafeDualArm(arms)
    try:
        safe.travel({"left": np.array([-0.2, 0.05, 0.03]), "right": np.array([0.25, -0.1, 0.05])})
        servo = arms.servo

        def stop_lands_here(targets: dict[str, np.ndarray]) -> None:
            safe.stop("stopped by sam: test")  # what the other thread does, at this instant
            servo(targets)

        monkeypatch.setattr(arms, "servo", stop_lands_here)
        with pytest.raises(Stopped, match="stopped by sam") as caught:
            safe.servo({"left": np.array([-0.2, 0.05, 0.029])})
        assert isinstance(caught.value.__cause__, ServoError)  # the driver did refuse it
        assert "halted" in str(caught.value.__cause__)
    finally:
        arms.close()


def test_the_factory_loads_by_name_and_connects(two_emulators: dict[str, BcapEmulator]) -> None:
    factory = load_factory("real.denso:arms")
    arms = factory(settings_for(two_emulators))
    try:
        assert isinstance(arms, DensoDualArm) and arms.control_period_s == 0.008
        assert all(emu.motor_on for emu in two_emulators.values())
    finally:
        arms.close()
    assert not any(emu.motor_on for emu in two_emulators.values())


def test_the_factory_reports_a_missing_controller_and_leaves_none_connected(
        two_emulators: dict[str, BcapEmulator]) -> None:
    settings = settings_for(two_emulators)
    dead = two_emulators["right"].port
    two_emulators["right"].close()
    with pytest.raises(Exception, match=rf"right arm .*127\.0\.0\.1:{dead}"):
        load_factory("real.denso:arms")(settings)
    assert two_emulators["left"].arm_holder is None and not two_emulators["left"].motor_on


# ---- the geometry is the simulator's ------------------------------------------------------
def test_the_default_bases_and_homes_are_the_simulated_cells() -> None:
    from sim.dual_arm import HOME
    from sim.kinematics import DualArmKinematics

    sim = DualArmKinematics()
    defaults = Settings(_env_file=None)  # type: ignore[call-arg]
    rng = np.random.default_rng(0)
    for side in SIDES:
        kin = Vs087Kinematics(parse_base_pose(getattr(defaults, f"denso_{side}_base")))
        for _ in range(20):
            q = rng.uniform(kin.lower, kin.upper)
            np.testing.assert_allclose(kin.tcp_pose(q).homogeneous,
                                       sim.tcp_pose(side, q).homogeneous, atol=1e-8)
        home = parse_joints_deg(getattr(defaults, f"denso_{side}_home_deg"))
        np.testing.assert_allclose(kin.tcp_pose(home).translation, HOME[side], atol=1e-4)
        q = kin.solve(HOME[side] + [0.05, 0.1, -0.1], home)
        np.testing.assert_allclose(kin.tcp_pose(q).translation, HOME[side] + [0.05, 0.1, -0.1],
                                   atol=1e-4)
