"""The b-CAP client's bytes against the protocol's layout, built here by hand field by field
(struct.pack of SOH, length, serial, reserved, id, count, each argument's length and VARIANT,
EOT), never with our own encoder; its reading of replies; malformed replies end in a clear
error within the timeout. Servers here are raw sockets on 127.0.0.1 speaking bytes we wrote."""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest

from real.denso.bcap import (
    BcapClient,
    BcapConnectionError,
    BcapError,
    BcapHresultError,
    BcapProtocolError,
    BcapTimeout,
    decode_packet,
    read_packet,
)

TIMEOUT_S = 0.5  # the client's reply timeout in these tests
PATIENCE_S = 10.0  # "not a hang": far above any machine's need

# ---- the protocol's layout, by hand -------------------------------------------------------
VT_EMPTY, VT_I4, VT_R8, VT_BSTR, VT_BOOL, VT_ARRAY = 0, 3, 5, 8, 11, 0x2000


def v_bstr(text: str) -> bytes:
    raw = text.encode("utf-16-le")
    return struct.pack("<H", VT_BSTR) + struct.pack("<I", 1) + struct.pack("<I", len(raw)) + raw


def v_i4(value: int) -> bytes:
    return struct.pack("<H", VT_I4) + struct.pack("<I", 1) + struct.pack("<i", value)


def v_r8_array(values: list[float]) -> bytes:
    return (struct.pack("<H", VT_R8 | VT_ARRAY) + struct.pack("<I", len(values))
            + b"".join(struct.pack("<d", v) for v in values))


def v_empty() -> bytes:
    return struct.pack("<H", VT_EMPTY) + struct.pack("<I", 1)


def packet(serial: int, code: int, *variants: bytes) -> bytes:
    args = b"".join(struct.pack("<I", len(v)) + v for v in variants)
    length = 1 + 4 + 2 + 2 + 4 + 2 + len(args) + 1
    return (bytes([0x01]) + struct.pack("<I", length) + struct.pack("<H", serial)
            + struct.pack("<h", 0) + struct.pack("<i", code) + struct.pack("<H", len(variants))
            + args + bytes([0x04]))


def read_request(conn: socket.socket) -> bytes:
    head = b""
    while len(head) < 5:
        chunk = conn.recv(5 - len(head))
        if not chunk:
            return b""
        head += chunk
    (length,) = struct.unpack("<I", head[1:5])
    rest = b""
    while len(rest) < length - 5:
        chunk = conn.recv(length - 5 - len(rest))
        if not chunk:
            return b""
        rest += chunk
    return head + rest


@contextmanager
def raw_server(answer: Callable[[bytes, socket.socket], None]) -> Iterator[tuple[int, list[bytes]]]:
    """Accepts clients one after the other; for each request calls ``answer(request,
    conn)``; records the requests."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    listener.settimeout(0.1)
    seen: list[bytes] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():  # one client at a time, as many as come
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with conn:
                conn.settimeout(0.1)
                while not stop.is_set():
                    try:
                        request = read_request(conn)
                    except TimeoutError:
                        continue
                    except OSError:
                        break
                    if not request:
                        break
                    seen.append(request)
                    try:
                        answer(request, conn)
                    except OSError:
                        break

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield listener.getsockname()[1], seen
    finally:
        stop.set()
        listener.close()
        thread.join(timeout=PATIENCE_S)


def serial_of(request: bytes) -> int:
    return struct.unpack("<H", request[5:7])[0]


def func_of(request: bytes) -> int:
    return struct.unpack("<i", request[9:13])[0]


# ---- golden requests ----------------------------------------------------------------------
def test_the_requests_the_cell_sends_are_the_protocols_bytes() -> None:
    replies = {1: lambda s: packet(s, 0), 3: lambda s: packet(s, 0, v_i4(17)),
               7: lambda s: packet(s, 0, v_i4(23)),
               64: lambda s: packet(s, 0, v_r8_array([1.0] * 8))}

    def answer(request: bytes, conn: socket.socket) -> None:
        conn.sendall(replies[func_of(request)](serial_of(request)))

    joints = [0.5, -31.25, 47.875, 0.0, -106.5, 12.0]
    with raw_server(answer) as (port, seen), BcapClient("127.0.0.1", port,
                                                         timeout_s=TIMEOUT_S) as client:
        client.service_start("")
        h_ctrl = client.controller_connect("", "CaoProv.DENSO.VRC", "localhost", "")
        h_robot = client.controller_getrobot(h_ctrl, "Arm", "")
        client.robot_execute(h_robot, "slvChangeMode", 0x102)
        client.robot_execute(h_robot, "slvMove", joints)
    assert (h_ctrl, h_robot) == (17, 23)
    assert seen[0] == packet(1, 1, v_bstr(""))
    assert seen[1] == packet(2, 3, v_bstr(""), v_bstr("CaoProv.DENSO.VRC"), v_bstr("localhost"),
                             v_bstr(""))
    assert seen[2] == packet(3, 7, v_i4(17), v_bstr("Arm"), v_bstr(""))
    assert seen[3] == packet(4, 64, v_i4(23), v_bstr("slvChangeMode"), v_i4(0x102))
    assert seen[4] == packet(5, 64, v_i4(23), v_bstr("slvMove"), v_r8_array(joints))
    # One of them spelled out byte by byte, so the helpers above are checked too.
    assert seen[2].hex(" ") == (
        "01 40 00 00 00 03 00 00 00 07 00 00 00 03 00 "  # SOH, 64 bytes, serial 3, rsv, id 7, 3
        "0a 00 00 00 03 00 01 00 00 00 11 00 00 00 "  # 10 bytes: VT_I4, 1, controller 17
        "10 00 00 00 08 00 01 00 00 00 06 00 00 00 41 00 72 00 6d 00 "  # 16 bytes: BSTR "Arm"
        "0a 00 00 00 08 00 01 00 00 00 00 00 00 00 "  # BSTR ""
        "04")


def test_serials_wrap_from_0xffff_to_1() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        conn.sendall(packet(serial_of(request), 0))

    with raw_server(answer) as (port, seen), BcapClient("127.0.0.1", port,
                                                         timeout_s=TIMEOUT_S) as client:
        client.serial = 0xFFFE
        for _ in range(3):
            client.service_stop()
    assert [serial_of(r) for r in seen] == [0xFFFE, 0xFFFF, 1]


# ---- replies ------------------------------------------------------------------------------
def test_still_executing_and_stale_replies_are_read_past() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        s = serial_of(request)
        conn.sendall(packet(s, 0x900))  # still executing
        conn.sendall(packet((s - 1) or 0xFFFF, 0, v_i4(99)))  # an earlier request's answer
        conn.sendall(packet(s, 0x900))
        conn.sendall(packet(s, 0, v_r8_array([1.5, 2.5])))

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client:
        assert client.robot_execute(5, "CurJnt") == [1.5, 2.5]


def test_keep_alives_carry_a_call_past_the_reply_timeout() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        s = serial_of(request)
        for _ in range(6):  # 6 × 0.2 s = 1.2 s, more than twice the 0.5 s timeout
            conn.sendall(packet(s, 0x900))
            time.sleep(0.2)
        conn.sendall(packet(s, 0))

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client:
        client.robot_move(5, 1, [[0.0] * 6, "J", "@E"])


def test_a_failure_hresult_says_which_call_failed_and_the_code() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        conn.sendall(packet(serial_of(request), struct.unpack("<i", bytes.fromhex(
            "57000780"))[0]))  # 0x80070057, E_INVALIDARG

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client:
        with pytest.raises(BcapHresultError) as info:
            client.robot_execute(5, "slvChangeMode", 0x999)
        assert client.connected  # a refusal is an answer: the link is fine
    assert info.value.hresult & 0xFFFFFFFF == 0x80070057
    assert "Robot_Execute('slvChangeMode')" in str(info.value)
    assert "0x80070057" in str(info.value) and "E_INVALIDARG" in str(info.value)


def test_decodes_the_variant_types_of_the_subset() -> None:
    raw = packet(7, 0, struct.pack("<H", 8 | VT_ARRAY) + struct.pack("<I", 2)
                 + struct.pack("<I", 2) + "a".encode("utf-16-le")
                 + struct.pack("<I", 4) + "bé".encode("utf-16-le"))
    assert decode_packet(raw).args == [["a", "bé"]]
    variant_array = (struct.pack("<H", 12 | VT_ARRAY) + struct.pack("<I", 4) + v_i4(-3)
                     + v_bstr("J") + v_r8_array([0.25]) + struct.pack("<HIh", VT_BOOL, 1, -1))
    decoded = decode_packet(packet(8, 0, variant_array, v_empty(),
                                   struct.pack("<HIh", 2, 1, -7),
                                   struct.pack("<HIf", 4, 1, 0.5)))
    assert decoded.serial == 8
    assert decoded.args == [[-3, "J", [0.25], True], None, -7, 0.5]


# ---- malformed and truncated replies ------------------------------------------------------
GOOD = packet(1, 0, v_i4(5))
MALFORMED = {
    "no SOH": b"\x02" + GOOD[1:],
    "no EOT": GOOD[:-1] + b"\x05",
    "length below the minimum": b"\x01" + struct.pack("<I", 9) + GOOD[5:],
    "length past the limit": b"\x01" + struct.pack("<I", 0x7FFFFFFF) + GOOD[5:],
    "an argument longer than the packet": packet(1, 0, v_i4(5))[:15] + struct.pack("<I", 999)
    + GOOD[19:],
    "an array count the packet cannot hold": packet(1, 0, struct.pack("<HI", VT_R8 | VT_ARRAY,
                                                                      10 ** 9)),
    "an unsupported VARIANT type": packet(1, 0, struct.pack("<HI", 0x48, 1) + b"\0" * 16),
    "bytes after the last argument": (lambda p: p[:1] + struct.pack("<I", len(p) + 2) + p[5:-1]
                                      + b"\0\0\x04")(GOOD),
    "a BSTR of odd length": packet(1, 0, struct.pack("<HII", VT_BSTR, 1, 3) + b"abc"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_a_malformed_reply_is_a_clear_error_and_drops_the_link(case: str) -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        bad = MALFORMED[case]
        conn.sendall(bad[:5] + struct.pack("<H", serial_of(request)) + bad[7:])

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client:
        t0 = time.perf_counter()
        with pytest.raises(BcapError) as info:
            client.robot_execute(5, "CurJnt")
        assert time.perf_counter() - t0 < PATIENCE_S
        assert not client.connected
        with pytest.raises(BcapConnectionError, match="not connected"):
            client.robot_execute(5, "CurJnt")
    assert isinstance(info.value, (BcapProtocolError, BcapTimeout)), info.value
    assert "Robot_Execute('CurJnt')" in str(info.value)


def test_a_reply_cut_short_by_a_close_says_truncated() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        reply = packet(serial_of(request), 0, v_r8_array([1.0] * 8))
        conn.sendall(reply[:20])
        conn.shutdown(socket.SHUT_RDWR)

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client, \
            pytest.raises(BcapProtocolError, match="truncated"):
        client.robot_execute(5, "CurJnt")


def test_a_reply_that_stalls_half_way_times_out() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        conn.sendall(packet(serial_of(request), 0, v_r8_array([1.0] * 8))[:20])  # then nothing

    with raw_server(answer) as (port, _), BcapClient("127.0.0.1", port,
                                                      timeout_s=TIMEOUT_S) as client:
        t0 = time.perf_counter()
        with pytest.raises(BcapTimeout, match=r"within 0\.5 s"):
            client.robot_execute(5, "CurJnt")
        assert time.perf_counter() - t0 < PATIENCE_S


def test_a_reply_that_never_comes_times_out_and_reconnect_opens_a_new_link() -> None:
    def answer(request: bytes, conn: socket.socket) -> None:
        if func_of(request) == 2:  # ServiceStop is answered, CurJnt never
            conn.sendall(packet(serial_of(request), 0))

    with raw_server(answer) as (port, seen):
        client = BcapClient("127.0.0.1", port, timeout_s=TIMEOUT_S)
        client.connect()
        with pytest.raises(BcapTimeout, match="Robot_Execute"):
            client.robot_execute(5, "CurJnt")
        assert not client.connected and len(seen) == 1
        client.reconnect()
        client.service_stop()
        assert [serial_of(r) for r in seen] == [1, 1]  # a new link starts its serials again
        client.close()


def test_no_controller_is_a_connection_error() -> None:
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now
    client = BcapClient("127.0.0.1", port, timeout_s=TIMEOUT_S)
    with pytest.raises(BcapConnectionError, match=f"127.0.0.1:{port}"):
        client.connect()


def test_a_socket_closed_under_a_reader_is_a_lost_connection_not_an_oserror() -> None:
    """Another thread closing the socket (a dropped link, the emulator's drop_connections)
    while a packet is being read: the reader says the connection was lost."""
    a, b = socket.socketpair()
    try:
        a.close()
        with pytest.raises(BcapConnectionError, match="connection lost"):
            read_packet(a, TIMEOUT_S, "b-CAP reply")
    finally:
        b.close()
