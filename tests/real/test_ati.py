"""ATI RDT on the wire: the request and record bytes against the protocol's layout (built here
by hand, not by our codec), and the sensor against the emulator (test equipment) over UDP on
127.0.0.1: streaming, tare, the pad's weight and the rotation into the table frame with numbers
worked out below, the filter's stated delay, a stopped stream, malformed datagrams, status
errors. Nothing here times speed; every wait has a limit."""

from __future__ import annotations

import http.server
import math
import socket
import struct
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from flatcell.config import Settings
from real.ati import AtiRdtSensor, parse_address, sensors
from real.ati.calibration import fetch_calibration, parse_netftapi2
from real.ati.emulator import RdtEmulator, main as emulator_main
from real.ati.rdt import (
    CMD_SET_BIAS,
    CMD_START_REALTIME,
    CMD_STOP,
    RdtClient,
    RdtError,
    RdtProtocolError,
    RdtRecord,
    RdtStale,
    RdtStatusError,
    pack_record,
    pack_request,
    status_words,
    unpack_records,
    unpack_request,
)
from real.ati.sensor import GRAVITY_M_S2, PAD_DOWN, LowPass
from real.ft import ForceSensor

CPF, CPT = 1_000_000.0, 1_000_000.0
RATE = 500.0
PATIENCE_S = 10.0  # far above what any wait here needs


def wait_for(cond: object, what: str, limit_s: float = PATIENCE_S) -> None:
    deadline = time.monotonic() + limit_s
    while not cond():  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {limit_s} s")
        time.sleep(0.005)


def rot_x(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class Wrench:
    """A settable sensor-frame reading for the emulator's callable."""

    def __init__(self) -> None:
        self.value = np.zeros(6)

    def __call__(self, _t: float) -> np.ndarray:
        return self.value


@pytest.fixture
def wrench() -> Wrench:
    return Wrench()


@pytest.fixture
def emulator(wrench: Wrench) -> Iterator[RdtEmulator]:
    emu = RdtEmulator(wrench, rate_hz=RATE, counts_per_force=CPF, counts_per_torque=CPT).start()
    yield emu
    emu.close()


def make_sensor(port: int, **kw: object) -> AtiRdtSensor:
    # Limits far above a loaded machine's gaps (a 0.1 s stale limit once failed the tare test at
    # load 9, the emulator's thread starved): the tests of staleness and of the start set their own.
    args: dict[str, object] = dict(counts_per_force=CPF, counts_per_torque=CPT, rate_hz=RATE,
                                   stale_timeout_s=2.0, start_timeout_s=10.0)
    args.update(kw)
    return AtiRdtSensor("127.0.0.1", port, **args)  # type: ignore[arg-type]


# ---- golden bytes --------------------------------------------------------------------------------
def test_request_bytes_match_the_protocol_layout() -> None:
    # uint16 header 0x1234, uint16 command, uint32 sample count, big-endian.
    assert pack_request(CMD_START_REALTIME) == bytes([0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0])
    assert pack_request(CMD_STOP) == bytes([0x12, 0x34, 0x00, 0x00, 0, 0, 0, 0])
    assert pack_request(CMD_SET_BIAS) == bytes([0x12, 0x34, 0x00, 0x42, 0, 0, 0, 0])
    assert pack_request(CMD_START_REALTIME, 1000) == bytes.fromhex("12340002000003e8")
    assert unpack_request(bytes.fromhex("12340002000003e8")).sample_count == 1000
    with pytest.raises(RdtProtocolError, match="header 0x4321"):
        unpack_request(bytes.fromhex("4321000200000000"))
    with pytest.raises(RdtProtocolError, match="8 bytes"):
        unpack_request(b"\x12\x34\x00")


def test_record_bytes_match_the_protocol_layout() -> None:
    # uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz.
    fields = [struct.pack(">I", 7), struct.pack(">I", 0x01020304), struct.pack(">I", 0),
              struct.pack(">i", -1), struct.pack(">i", 1_000_000), struct.pack(">i", -2_500_000),
              struct.pack(">i", 2**31 - 1), struct.pack(">i", -(2**31)), struct.pack(">i", 12)]
    wire = b"".join(fields)
    assert len(wire) == 36
    assert wire[12:24] == bytes.fromhex("ffffffff 000f4240 ffd9da60")
    [rec] = unpack_records(wire)
    assert rec == RdtRecord(7, 0x01020304, 0, (-1, 1_000_000, -2_500_000, 2**31 - 1, -(2**31),
                                                12))
    assert pack_record(rec) == wire
    # Buffered mode: records back to back in one datagram.
    assert [r.rdt_sequence for r in unpack_records(wire + wire)] == [7, 7]
    for bad in (b"", wire[:35], wire + b"\x00", b"\x12\x34\x00\x02\x00\x00\x00\x00"):
        with pytest.raises(RdtProtocolError, match="whole 36-byte records"):
            unpack_records(bad)


def test_status_words() -> None:
    assert status_words(0) == "healthy"
    assert status_words(0x80000004) == "broken gage"
    assert status_words(0xC0000000) == "force/torque out of range"
    assert status_words(0x00010000) == "monitor condition latched"
    assert "reserved bit 9" in status_words(0x80000200)


# ---- the filter ----------------------------------------------------------------------------------
def test_filter_delay_is_the_stated_one() -> None:
    f = LowPass(30.0, 1000.0)
    a = 1 - math.exp(-2 * math.pi * 30 / 1000)  # 0.171796
    assert f.a == pytest.approx(a)
    assert f.delay_samples == pytest.approx((1 - a) / a) == pytest.approx(4.8209, abs=1e-4)
    assert f.delay_s == pytest.approx(0.0048209, abs=1e-7)
    step = np.zeros((400, 6))
    step[100:] = 1.0
    y = f.run(step)[:, 2]
    # The area between the step and the response is the delay (samples).
    assert float(np.sum(1.0 - y[100:])) == pytest.approx(f.delay_samples, rel=1e-9)
    assert y[100] == pytest.approx(a)  # the first sample after the step
    assert LowPass(0.0, 1000.0).delay_samples == 0.0
    with pytest.raises(ValueError, match="cutoff"):
        LowPass(600.0, 1000.0)


# ---- client and emulator over UDP ---------------------------------------------------------------
def test_streaming_and_a_constant_reading(emulator: RdtEmulator, wrench: Wrench) -> None:
    wrench.value = np.array([0.25, -0.5, 3.0, 0.01, -0.02, 0.003])
    with make_sensor(emulator.port) as s:
        assert isinstance(s, ForceSensor)
        recs = s.client.collect(100)
        seqs = [r.rdt_sequence for r in recs]
        assert seqs == sorted(seqs) and len(set(seqs)) == 100
        assert recs[-1].counts == (250_000, -500_000, 3_000_000, 10_000, -20_000, 3_000)
        np.testing.assert_allclose(s.sensor_wrench(), wrench.value, atol=1e-6)
        st = s.client.stats
        assert st.received >= 100 and st.malformed == 0 and st.out_of_order == 0
        assert st.rate_hz() > 0
    assert emulator.requests[0] == (CMD_START_REALTIME, 0)
    wait_for(lambda: emulator.requests[-1] == (CMD_STOP, 0), "the stop request")
    wait_for(lambda: not emulator.streaming, "the emulator stops")


def test_tare_pad_weight_and_rotation_into_the_table_frame(emulator: RdtEmulator,
                                                           wrench: Wrench) -> None:
    m, com, face = 0.2, np.array([0.0, 0.0, 0.03]), np.array([0.0, 0.0, 0.06])
    w = m * GRAVITY_M_S2  # 1.96133 N
    bias = np.array([1.5, -2.0, 4.0, 0.1, -0.05, 0.02])
    emulator.bias = bias
    s = make_sensor(emulator.port, pad_mass_kg=m, pad_com_m=com, pad_offset_m=face,
                    filter_hz=30.0).start()
    try:
        # Tare with the pad pointing down (sensor z down, R0 = rot_x(π)): the pad's weight in
        # the sensor frame is R0ᵀ·(0, 0, −w) = (0, 0, +w), no torque (its centre is on z).
        wrench.value = np.array([0.0, 0.0, w, 0.0, 0.0, 0.0])
        s.client.collect(50)
        s.tare(PAD_DOWN)
        np.testing.assert_allclose(s.bias, bias, atol=2e-6)
        s.client.collect(300)  # the filter settles: (1 − a)^300 ≈ 0
        np.testing.assert_allclose(s.wrench(PAD_DOWN), np.zeros(6), atol=1e-5)

        # Pressed: the table pushes the pad up (table +z = sensor −z at R0) with 3 N and
        # sideways with 1 N (sensor +x = table +x), both at the face centre: about the sensor
        # origin the torque is face × F = (0, 0, 0.06) × (1, 0, −3) = (0, 0.06, 0); about the
        # face centre, none.
        F = np.array([1.0, 0.0, -3.0])
        wrench.value = np.concatenate([F + [0, 0, w], np.cross(face, F)])
        s.client.collect(300)
        np.testing.assert_allclose(s.wrench(PAD_DOWN), [1.0, 0.0, 3.0, 0.0, 0.0, 0.0],
                                   atol=1e-5)

        # Turned 90° about table x, R1 = rot_x(π/2) (sensor z along table −y). The weight in the
        # sensor frame: R1ᵀ·(0, 0, −w) = (0, −w, 0); its torque com × f = (0.03·w, 0, 0).
        # Contact (sensor frame) F = (0.5, −1, 2) N, τ = (0.01, 0.02, −0.005) N·m about the
        # sensor origin. About the face: τ − face × F = τ − (0.06, 0.03, 0)
        # = (−0.05, −0.01, −0.005). In the table frame: R1·F = (0.5, −2, −1),
        # R1·τ_face = (−0.05, 0.005, −0.01).
        R1 = rot_x(math.pi / 2)
        weight = np.array([0.0, -w, 0.0, 0.03 * w, 0.0, 0.0])
        wrench.value = weight + np.array([0.5, -1.0, 2.0, 0.01, 0.02, -0.005])
        s.client.collect(300)
        np.testing.assert_allclose(s.wrench(R1), [0.5, -2.0, -1.0, -0.05, 0.005, -0.01],
                                   atol=1e-5)

        # A tare at R1 (nothing touching) then gives zero there too.
        wrench.value = weight
        s.client.collect(300)
        s.tare(R1)
        np.testing.assert_allclose(s.bias, bias, atol=2e-6)
        np.testing.assert_allclose(s.wrench(R1), np.zeros(6), atol=1e-5)
        with pytest.raises(ValueError, match="rotation matrix"):
            s.wrench(np.eye(3) * 2)
    finally:
        s.close()


def test_the_filter_delay_on_the_wire(wrench: Wrench) -> None:
    """A 1 N step in Fz at record 50 of the stream (t = 0.1 s at 500 Hz): the area between the
    step and what the sensor hands out is the stated delay."""
    def step(t: float) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0 if t >= 50 / RATE - 1e-9 else 0.0, 0.0, 0.0, 0.0])

    with RdtEmulator(step, rate_hz=RATE) as emu, make_sensor(emu.port, filter_hz=20.0) as s:
        s.client.collect(200)
        seq, raw, filt = s.recent()
        k = np.flatnonzero(seq >= 51)  # rdt_sequence = record index + 1
        assert raw[k[0], 2] == 1.0 and raw[k[0] - 1, 2] == 0.0
        window = seq[k[0]:]
        assert np.all(np.diff(window) == 1), "records lost on loopback"
        area = float(np.sum(1.0 - filt[k[0]:, 2]))
        assert area == pytest.approx(s.filter.delay_samples, rel=1e-3)
        assert area / RATE == pytest.approx(s.filter_delay_s, rel=1e-3)
        a = 1 - math.exp(-2 * math.pi * 20 / RATE)
        assert s.filter_delay_s == pytest.approx((1 - a) / a / RATE)  # 7.5 ms at 20 Hz, 500 Hz


def test_a_stopped_stream_is_an_error_within_the_limit(wrench: Wrench) -> None:
    emu = RdtEmulator(wrench, rate_hz=RATE).start()
    s = make_sensor(emu.port, stale_timeout_s=0.08).start()
    try:
        s.client.collect(20)
        s.wrench(PAD_DOWN)
        emu.close()
        errors: list[Exception] = []

        def stale() -> bool:
            try:
                s.wrench(PAD_DOWN)
            except RdtStale as e:
                errors.append(e)
                return True
            return False

        wait_for(stale, "a stale error")
        assert "no RDT record for" in str(errors[0]) and "limit 80 ms" in str(errors[0])
        t0 = time.monotonic()
        with pytest.raises(RdtStale, match=r"stream stopped|records in"):
            s.tare()
        assert time.monotonic() - t0 < PATIENCE_S
    finally:
        s.close()


def test_no_sensor_there_is_a_clear_error() -> None:
    port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port.bind(("127.0.0.1", 0))  # a port that answers nothing
    try:
        s = make_sensor(port.getsockname()[1], start_timeout_s=0.3)
        with pytest.raises(RdtStale, match=r"no RDT record within 0\.3 s of the start request"):
            s.start()
        s.close()
        with pytest.raises(RdtError, match="closed"):
            s.sensor_wrench()
    finally:
        port.close()


def test_malformed_datagrams_both_ways(emulator: RdtEmulator) -> None:
    with make_sensor(emulator.port) as s:
        s.client.collect(10)
        assert s.client._sock is not None
        client_addr = s.client._sock.getsockname()
        for junk in (b"", b"\x00" * 35, b"\xff" * 37, b"hello"):
            emulator.sock.sendto(junk, client_addr)
        wait_for(lambda: s.client.stats.malformed == 4, "four malformed datagrams counted")
        # The emulator ignores requests that are not 8 bytes with the 0x1234 header.
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for junk in (b"\x12\x34", bytes.fromhex("4321000200000000"), b"\x00" * 64):
            probe.sendto(junk, (emulator.host, emulator.port))
        probe.close()
        wait_for(lambda: emulator.malformed == 3, "the emulator counts three")
        s.client.collect(10)
        assert np.all(np.isfinite(s.wrench(PAD_DOWN)))


def test_sequence_gaps_late_records_and_wraparound() -> None:
    """The test plays the sensor: it reads the client's start request and sends chosen
    rdt_sequence numbers."""
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.bind(("127.0.0.1", 0))
    sensor.settimeout(PATIENCE_S)
    client = RdtClient("127.0.0.1", sensor.getsockname()[1], stale_timeout_s=5.0,
                       start_timeout_s=PATIENCE_S)
    try:
        starter = threading.Thread(target=client.start)
        starter.start()
        request, addr = sensor.recvfrom(64)
        assert request == bytes.fromhex("1234000200000000")

        def send(seq: int, status: int = 0) -> None:
            sensor.sendto(pack_record(RdtRecord(seq, 0, status, (0, 0, 1000, 0, 0, 0))), addr)

        send(1)
        starter.join(PATIENCE_S)
        for seq in (2, 3, 6, 5, 7, 7):
            send(seq)
        wait_for(lambda: client.stats.received == 5 and client.stats.out_of_order == 2,
                 "5 accepted, 2 late or repeated")
        assert client.stats.lost == 2  # 4 and 5 missing when 6 came
        rec, _age = client.latest()
        assert rec.rdt_sequence == 7
        # A new stream (a second start request) counts from scratch; the count wraps.
        starter = threading.Thread(target=client.start)
        starter.start()
        assert sensor.recvfrom(64)[0] == bytes.fromhex("1234000200000000")
        send(2**32 - 2)
        starter.join(PATIENCE_S)
        for seq in (2**32 - 1, 0, 1):
            send(seq)
        wait_for(lambda: client.stats.received == 4, "the wrap accepted")
        assert client.stats.lost == 0 and client.stats.out_of_order == 0
        send(2, status=0x80000004)
        wait_for(lambda: client.stats.last_status != 0, "the flagged record")
        with pytest.raises(RdtStatusError, match="0x80000004 at record 2: broken gage"):
            client.latest()
    finally:
        client.close()
        sensor.close()


def test_status_error_from_the_emulator(emulator: RdtEmulator) -> None:
    with make_sensor(emulator.port) as s:
        s.client.collect(5)
        emulator.status = 0xC0000000
        with pytest.raises(RdtStatusError, match="force/torque out of range"):
            s.client.collect(5)
        with pytest.raises(RdtStatusError):
            s.wrench(PAD_DOWN)
        emulator.status = 0x00010000  # latched monitor condition: not an error
        # Records already on their way still carry the error: wait for the new status.
        deadline = time.monotonic() + PATIENCE_S
        while True:
            try:
                s.client.collect(5)
                break
            except RdtStatusError:
                assert time.monotonic() < deadline, "the status never cleared"
        s.wrench(PAD_DOWN)


def test_noise_at_rest(wrench: Wrench) -> None:
    with RdtEmulator(wrench, rate_hz=RATE, noise_force_n=0.05, noise_torque_nm=0.002,
                     seed=3) as emu, make_sensor(emu.port, filter_hz=30.0) as s:
        r = s.noise(1000)
        assert r.n == 1000 and r.rate_hz > 0
        np.testing.assert_allclose(r.std_raw, [0.05] * 3 + [0.002] * 3, rtol=0.15)
        # A first-order low-pass passes a/(2 − a) of white noise's variance.
        ratio = math.sqrt(s.filter.a / (2 - s.filter.a))
        np.testing.assert_allclose(r.std_filtered / r.std_raw, ratio, rtol=0.3)
        assert "samples at" in r.lines()[0]


def test_the_emulators_sensor_bias_and_sample_count(wrench: Wrench) -> None:
    wrench.value = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    with RdtEmulator(wrench, rate_hz=RATE) as emu, make_sensor(emu.port) as s:
        s.client.collect(5)
        s.client.set_sensor_bias()
        wait_for(lambda: emu.requests[-1][0] == CMD_SET_BIAS, "the bias request")
        recs = s.client.collect(5)
        assert recs[-1].counts[2] == 0
        s.client.start(sample_count=20)
        wait_for(lambda: not emu.streaming, "a 20-record stream ends")
        assert s.client.stats.received <= 20


# ---- configuration -------------------------------------------------------------------------------
NETFTAPI2 = """<?xml version="1.0" encoding="utf-8"?>
<netft><prodname>Ethernet Axia80-M20</prodname><setcfgsel>0</setcfgsel>
<cfgcpf>1000000</cfgcpf><cfgcpt>1000000</cfgcpt><scfgfu>N</scfgfu><scfgtu>Nm</scfgtu>
<comrdtrate>1000</comrdtrate></netft>"""


def test_counts_per_unit_from_the_sensor_xml() -> None:
    cal = parse_netftapi2(NETFTAPI2)
    assert (cal.counts_per_force, cal.counts_per_torque) == (1e6, 1e6)
    assert cal.rdt_rate_hz == 1000 and cal.product == "Ethernet Axia80-M20"
    with pytest.raises(RdtError, match="set it to N and Nm"):
        parse_netftapi2(NETFTAPI2.replace("<scfgfu>N<", "<scfgfu>lbf<"))
    with pytest.raises(RdtError, match="no <cfgcpt>"):
        parse_netftapi2(NETFTAPI2.replace("<cfgcpt>1000000</cfgcpt>", ""))
    with pytest.raises(RdtError, match="must be positive"):
        parse_netftapi2(NETFTAPI2.replace("<cfgcpf>1000000", "<cfgcpf>0"))
    with pytest.raises(RdtError, match="DTD"):
        parse_netftapi2('<!DOCTYPE x [<!ENTITY a "b">]>' + NETFTAPI2.split("?>", 1)[1])
    with pytest.raises(RdtError, match="not XML"):
        parse_netftapi2("<netft>")


def test_counts_per_unit_fetched_over_http() -> None:
    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = NETFTAPI2.encode()
            self.send_response(200 if self.path == "/netftapi2.xml" else 404)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            return None

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        cal = fetch_calibration(f"127.0.0.1:{server.server_address[1]}", timeout_s=5.0)
        assert cal.counts_per_torque == 1e6
    finally:
        server.shutdown()
        server.server_close()
        thread.join(PATIENCE_S)


def test_addresses() -> None:
    assert parse_address("192.168.1.1") == ("192.168.1.1", 49152)
    assert parse_address("ft-left:50000") == ("ft-left", 50000)
    assert parse_address("[fe80::1]:49153") == ("fe80::1", 49153)
    assert parse_address("fe80::1") == ("fe80::1", 49152)
    for bad in ("", "host:0", "host:x", ":49152"):
        with pytest.raises(ValueError):
            parse_address(bad)


def test_the_factory_from_settings(emulator: RdtEmulator, wrench: Wrench) -> None:
    wrench.value = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    settings = Settings(ati_left=f"127.0.0.1:{emulator.port}", ati_right="", ati_rate_hz=RATE,
                        ati_pad_mass_kg=0.0, _env_file=None)
    found = sensors(settings)
    try:
        assert list(found) == ["left"]
        s = found["left"]
        assert s.filter_delay_s == pytest.approx(LowPass(30.0, RATE).delay_s)
        s.client.collect(100)
        np.testing.assert_allclose(s.wrench(PAD_DOWN), [0, 0, -1.0, 0, 0, 0], atol=1e-3)
    finally:
        for x in found.values():
            x.close()
    dead = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dead.bind(("127.0.0.1", 0))
    try:
        bad = Settings(ati_left=f"127.0.0.1:{emulator.port}",
                       ati_right=f"127.0.0.1:{dead.getsockname()[1]}", _env_file=None)
        with pytest.raises(RdtStale, match="no RDT record within"):
            sensors(bad)
    finally:
        dead.close()


def test_the_emulator_entry_point(capsys: pytest.CaptureFixture[str]) -> None:
    emulator_main(["--port", "0", "--rate", "100", "--fz", "2.5", "--seconds", "0.2"])
    assert "ATI RDT emulator (test equipment) on udp://127.0.0.1:" in capsys.readouterr().out
