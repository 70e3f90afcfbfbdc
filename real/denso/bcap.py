"""A b-CAP client: DENSO's binary protocol to ORiN objects on an RC8/RC8A controller.

Written from the public protocol as DENSO's open-source clients implement it (DENSORobot's
orin_bcap C/Python clients and the bcap_core of denso_robot_ros2, read for the facts only):

    packet   SOH 0x01 | uint32 total length (SOH to EOT) | uint16 serial | int16 reserved (0
             over TCP) | int32 function id (request) or HRESULT (reply) | uint16 argument
             count | arguments | EOT 0x04
    argument uint32 byte length of the VARIANT that follows | VARIANT
    VARIANT  uint16 VT | uint32 element count (1 for a scalar) | data
             scalars little-endian; BSTR: uint32 byte length + UTF-16LE; BOOL: int16 −1/0;
             VT_ARRAY | VT: `count` elements back to back; VT_ARRAY | VT_VARIANT: `count`
             VARIANTs (type, count, data) without the per-argument length

Everything is little-endian. A request's serial runs 1..0xFFFF and wraps to 1. The controller
may answer a long call (a blocking move) with "still executing" packets (HRESULT 0x900, sent at
the WDT interval given to ServiceStart) before the result: the client keeps reading until a
reply carries its serial and another HRESULT. Every read is bounded by the socket timeout, and a
malformed, truncated or oversized reply raises `BcapProtocolError` and drops the link (the byte
stream cannot be trusted after it); `BcapClient.reconnect` opens a new one.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

SOH = 0x01
EOT = 0x04
HEADER = struct.Struct("<BIHhiH")  # SOH, length, serial, reserved, id/HRESULT, argument count
MIN_PACKET = HEADER.size + 1  # 16: a packet without arguments
MAX_PACKET = 16 * 1024 * 1024  # no reply of this subset comes near; a larger length is garbage
MAX_DEPTH = 4  # nested VARIANT arrays
DEFAULT_PORT = 5007
DEFAULT_TIMEOUT_S = 3.0


class VT(IntEnum):
    EMPTY = 0
    NULL = 1
    I2 = 2
    I4 = 3
    R4 = 4
    R8 = 5
    CY = 6
    DATE = 7
    BSTR = 8
    ERROR = 10
    BOOL = 11
    VARIANT = 12
    UI1 = 17
    UI2 = 18
    UI4 = 19
    I8 = 20
    UI8 = 21
    ARRAY = 0x2000


# Fixed-size element types: struct format and size.
_FIXED: dict[int, tuple[str, int]] = {
    VT.I2: ("h", 2), VT.I4: ("i", 4), VT.R4: ("f", 4), VT.R8: ("d", 8), VT.CY: ("q", 8),
    VT.DATE: ("d", 8), VT.ERROR: ("i", 4), VT.BOOL: ("h", 2), VT.UI1: ("B", 1),
    VT.UI2: ("H", 2), VT.UI4: ("I", 4), VT.I8: ("q", 8), VT.UI8: ("Q", 8)}


class FuncId(IntEnum):
    """The function ids of the subset (DENSO's bcap_funcid.h numbering)."""

    SERVICE_START = 1
    SERVICE_STOP = 2
    CONTROLLER_CONNECT = 3
    CONTROLLER_DISCONNECT = 4
    CONTROLLER_GETROBOT = 7
    CONTROLLER_GETVARIABLE = 9
    CONTROLLER_EXECUTE = 17
    ROBOT_GETVARIABLE = 62
    ROBOT_EXECUTE = 64
    ROBOT_MOVE = 72
    ROBOT_RELEASE = 84
    VARIABLE_GETVALUE = 101
    VARIABLE_PUTVALUE = 102
    VARIABLE_RELEASE = 111


FUNC_NAMES = {1: "Service_Start", 2: "Service_Stop", 3: "Controller_Connect",
                   4: "Controller_Disconnect", 7: "Controller_GetRobot",
                   9: "Controller_GetVariable", 17: "Controller_Execute",
                   62: "Robot_GetVariable", 64: "Robot_Execute", 72: "Robot_Move",
                   84: "Robot_Release", 101: "Variable_GetValue", 102: "Variable_PutValue",
              111: "Variable_Release"}
MAX_FUNC_ID = 137

# HRESULTs (as signed int32, the way they travel).
S_OK = 0
S_FALSE = 1
S_EXECUTING = 0x00000900


def _signed(code: int) -> int:
    return code - (1 << 32) if code & 0x80000000 else code


E_FAIL = _signed(0x80004005)
E_NOTIMPL = _signed(0x80004001)
E_INVALIDARG = _signed(0x80070057)
E_HANDLE = _signed(0x80070006)
E_ACCESSDENIED = _signed(0x80070005)
E_UNEXPECTED = _signed(0x8000FFFF)
E_TIMEOUT = _signed(0x80000900)
E_NOT_CONNECTED = _signed(0x80000902)
E_INVALIDPACKET = _signed(0x80010000)
E_BUSY_PROC = _signed(0x800700AA)
E_CAO_OBJECT_NOTFOUND = _signed(0x80000204)
E_CAO_PROV_INVALID = _signed(0x80000201)
E_CAO_VARIANT_TYPE_NOSUPPORT = _signed(0x80000203)

HRESULT_NAMES = {S_OK: "S_OK", S_FALSE: "S_FALSE", S_EXECUTING: "S_EXECUTING",
                 E_FAIL: "E_FAIL", E_NOTIMPL: "E_NOTIMPL", E_INVALIDARG: "E_INVALIDARG",
                 E_HANDLE: "E_HANDLE", E_ACCESSDENIED: "E_ACCESSDENIED",
                 E_UNEXPECTED: "E_UNEXPECTED", E_TIMEOUT: "E_TIMEOUT",
                 E_NOT_CONNECTED: "E_NOT_CONNECTED", E_INVALIDPACKET: "E_INVALIDPACKET",
                 E_BUSY_PROC: "E_BUSY_PROC", E_CAO_OBJECT_NOTFOUND: "E_CAO_OBJECT_NOTFOUND",
                 E_CAO_PROV_INVALID: "E_CAO_PROV_INVALID",
                 E_CAO_VARIANT_TYPE_NOSUPPORT: "E_CAO_VARIANT_TYPE_NOSUPPORT"}


def failed(hresult: int) -> bool:
    return hresult < 0


def hresult_text(hresult: int) -> str:
    name = HRESULT_NAMES.get(hresult)
    hexa = f"0x{hresult & 0xFFFFFFFF:08X}"
    return f"{hexa} ({name})" if name else hexa


# ---- errors --------------------------------------------------------------------------------
class BcapError(RuntimeError):
    """Anything that went wrong talking b-CAP."""


class BcapHresultError(BcapError):
    """The controller answered a call with a failure HRESULT."""

    def __init__(self, call: str, hresult: int, detail: str = "") -> None:
        self.call = call
        self.hresult = hresult
        self.detail = detail
        super().__init__(f"{call} failed: HRESULT {hresult_text(hresult)}"
                         + (f": {detail}" if detail else ""))


class BcapProtocolError(BcapError):
    """Bytes that are not a b-CAP packet (malformed, truncated, oversized, wrong reply)."""


class BcapTimeout(BcapError, TimeoutError):
    """No (whole) reply within the timeout."""


class BcapConnectionError(BcapError, ConnectionError):
    """The link is down (refused, reset, closed by the peer, or dropped after an error)."""


# ---- values --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Variant:
    """A value with an explicit VARIANT type, for the types Python values do not pick by
    themselves (VT_I2, VT_R4, VT_UI4, a VT_R4 array, ...). ``vt`` may include VT_ARRAY."""

    vt: int
    value: Any


def _vt_of(value: Any) -> tuple[int, Any]:
    """The VARIANT type a Python value travels as: None → EMPTY, bool → BOOL, int → I4,
    float → R8, str → BSTR, bytes → UI1 array, a sequence of one of these → its array, a mixed
    sequence → VARIANT array; a numpy float array → R8 array, int array → I4 array."""
    if isinstance(value, Variant):
        return value.vt, value.value
    if value is None:
        return VT.EMPTY, None
    if isinstance(value, (bool, np.bool_)):
        return VT.BOOL, bool(value)
    if isinstance(value, (int, np.integer)):
        return VT.I4, int(value)
    if isinstance(value, (float, np.floating)):
        return VT.R8, float(value)
    if isinstance(value, str):
        return VT.BSTR, value
    if isinstance(value, (bytes, bytearray)):
        return VT.ARRAY | VT.UI1, bytes(value)
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"b-CAP arrays are one-dimensional, not shape {value.shape}")
        if np.issubdtype(value.dtype, np.floating):
            return VT.ARRAY | VT.R8, [float(v) for v in value]
        if np.issubdtype(value.dtype, np.integer):
            return VT.ARRAY | VT.I4, [int(v) for v in value]
        raise ValueError(f"no b-CAP array type for numpy dtype {value.dtype}")
    if isinstance(value, (list, tuple)):
        if not value:
            return VT.EMPTY, None  # as DENSO's clients send an empty list
        kinds = {_vt_of(v)[0] for v in value}
        if len(kinds) == 1:
            (kind,) = kinds
            if not kind & VT.ARRAY and kind not in (VT.EMPTY, VT.NULL):
                return VT.ARRAY | kind, [_vt_of(v)[1] for v in value]
        return VT.ARRAY | VT.VARIANT, list(value)
    raise ValueError(f"no b-CAP VARIANT type for {type(value).__name__}")


def _bstr(text: str) -> bytes:
    raw = text.encode("utf-16-le")
    return struct.pack("<I", len(raw)) + raw


def _element(vt: int, v: Any) -> bytes:
    if vt == VT.BSTR:
        return _bstr(str(v))
    if vt == VT.BOOL:
        return struct.pack("<h", -1 if v else 0)
    fmt = _FIXED.get(vt)
    if fmt is None:
        raise ValueError(f"VARIANT type {vt} is not supported")
    return struct.pack("<" + fmt[0], v)


def encode_variant(value: Any, depth: int = 0) -> bytes:
    """One VARIANT: uint16 VT, uint32 count, data."""
    if depth > MAX_DEPTH:
        raise ValueError("VARIANT arrays nested too deep")
    vt, v = _vt_of(value)
    if vt in (VT.EMPTY, VT.NULL):
        return struct.pack("<HI", vt, 1)
    if not vt & VT.ARRAY:
        return struct.pack("<HI", vt, 1) + _element(vt, v)
    base = vt & ~VT.ARRAY
    if base == VT.UI1:
        data = bytes(v)
        return struct.pack("<HI", vt, len(data)) + data
    items = list(v)
    if base == VT.VARIANT:
        body = b"".join(encode_variant(item, depth + 1) for item in items)
    else:
        body = b"".join(_element(base, item) for item in items)
    return struct.pack("<HI", vt, len(items)) + body


def encode_packet(serial: int, code: int, args: Sequence[Any] = (), reserved: int = 0) -> bytes:
    """A whole packet: a request (``code`` = function id) or a reply (``code`` = HRESULT)."""
    if not 0 <= serial <= 0xFFFF:
        raise ValueError(f"serial {serial} is not a uint16")
    body = b""
    for arg in args:
        var = encode_variant(arg)
        body += struct.pack("<I", len(var)) + var
    length = HEADER.size + len(body) + 1
    return HEADER.pack(SOH, length, serial, reserved, code, len(args)) + body + bytes([EOT])


@dataclass(frozen=True)
class Packet:
    serial: int
    reserved: int
    code: int  # function id of a request, HRESULT of a reply
    args: list[Any]


class _Reader:
    """Bounded reads over one packet's bytes: running past the end is a protocol error."""

    def __init__(self, data: bytes, what: str) -> None:
        self.data = memoryview(data)
        self.pos = 0
        self.what = what

    def left(self) -> int:
        return len(self.data) - self.pos

    def take(self, n: int) -> memoryview:
        if n < 0 or n > self.left():
            raise BcapProtocolError(f"{self.what}: truncated (needs {n} more bytes at offset "
                                    f"{self.pos}, {self.left()} left)")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str) -> tuple[Any, ...]:
        st = struct.Struct("<" + fmt)
        return st.unpack(self.take(st.size))


def _decode_element(r: _Reader, vt: int) -> Any:
    if vt == VT.BSTR:
        (n,) = r.unpack("I")
        if n % 2:
            raise BcapProtocolError(f"{r.what}: BSTR of odd byte length {n}")
        try:
            return bytes(r.take(n)).decode("utf-16-le")
        except UnicodeDecodeError as exc:
            raise BcapProtocolError(f"{r.what}: BSTR is not UTF-16LE ({exc})") from None
    if vt == VT.BOOL:
        return r.unpack("h")[0] != 0
    return r.unpack(_FIXED[vt][0])[0]


def _decode_variant(r: _Reader, depth: int = 0) -> Any:
    if depth > MAX_DEPTH:
        raise BcapProtocolError(f"{r.what}: VARIANT arrays nested deeper than {MAX_DEPTH}")
    vt, count = r.unpack("HI")
    if vt in (VT.EMPTY, VT.NULL):
        return None
    base = vt & ~VT.ARRAY
    known = base in _FIXED or base in (VT.BSTR, VT.VARIANT)
    if not known or (base == VT.VARIANT and not vt & VT.ARRAY):
        raise BcapProtocolError(f"{r.what}: unsupported VARIANT type 0x{vt:04X}")
    if not vt & VT.ARRAY:
        if count != 1:
            raise BcapProtocolError(f"{r.what}: scalar VARIANT with count {count}")
        return _decode_element(r, vt)
    # Every element takes at least this many bytes: a count the packet cannot hold is garbage
    # (and would otherwise make us loop over billions of elements).
    least = {VT.BSTR: 4, VT.VARIANT: 6}.get(base) or _FIXED[base][1]
    if count * least > r.left():
        raise BcapProtocolError(f"{r.what}: array of {count} elements does not fit in the "
                                f"{r.left()} bytes left")
    if base == VT.UI1:
        return bytes(r.take(count))
    if base == VT.VARIANT:
        return [_decode_variant(r, depth + 1) for _ in range(count)]
    return [_decode_element(r, base) for _ in range(count)]


def decode_packet(data: bytes, what: str = "b-CAP packet") -> Packet:
    """Parse one whole packet (SOH to EOT); anything else raises BcapProtocolError."""
    if len(data) < MIN_PACKET:
        raise BcapProtocolError(f"{what}: {len(data)} bytes, shorter than the {MIN_PACKET} of "
                                "an empty packet")
    r = _Reader(data, what)
    soh, length, serial, reserved, code, argc = r.unpack("BIHhiH")
    if soh != SOH:
        raise BcapProtocolError(f"{what}: starts with 0x{soh:02X}, not SOH 0x01")
    if length != len(data):
        raise BcapProtocolError(f"{what}: length field says {length} bytes, got {len(data)}")
    if data[-1] != EOT:
        raise BcapProtocolError(f"{what}: ends with 0x{data[-1]:02X}, not EOT 0x04")
    body = _Reader(bytes(r.take(r.left() - 1)), what)
    args = []
    for i in range(argc):
        (n,) = body.unpack("I")
        if n < 6 or n > body.left():
            raise BcapProtocolError(f"{what}: argument {i + 1} of {argc} claims {n} bytes, "
                                    f"{body.left()} left")
        arg = _Reader(bytes(body.take(n)), f"{what}, argument {i + 1}")
        args.append(_decode_variant(arg))
        if arg.left():
            raise BcapProtocolError(f"{what}: argument {i + 1} has {arg.left()} bytes past "
                                    "its VARIANT")
    if body.left():
        raise BcapProtocolError(f"{what}: {body.left()} bytes after the last argument")
    return Packet(serial=serial, reserved=reserved, code=code, args=args)


def read_packet(sock: socket.socket, timeout_s: float, what: str = "b-CAP reply", *,
                max_length: int = MAX_PACKET) -> bytes:
    """One packet's bytes from a stream, within ``timeout_s`` overall (not per byte: a peer
    trickling bytes cannot hold us). Raises BcapTimeout, BcapConnectionError (closed) or
    BcapProtocolError (no SOH, a length out of range, no EOT)."""
    deadline = time.monotonic() + timeout_s

    def exactly(n: int) -> bytes:
        chunks: list[bytes] = []
        got = 0
        while got < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BcapTimeout(f"{what}: no whole packet within {timeout_s:g} s "
                                  f"({got} of {n} bytes of a part)")
            try:
                sock.settimeout(left)  # a socket closed by another thread: OSError here too
                chunk = sock.recv(n - got)
            except TimeoutError:
                raise BcapTimeout(f"{what}: no whole packet within {timeout_s:g} s") from None
            except OSError as exc:
                raise BcapConnectionError(f"{what}: connection lost ({exc})") from None
            if not chunk:
                raise BcapConnectionError(f"{what}: the peer closed the connection"
                                          + (" mid-packet" if got or chunks else ""))
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    head = exactly(5)
    if head[0] != SOH:
        raise BcapProtocolError(f"{what}: starts with 0x{head[0]:02X}, not SOH 0x01")
    (length,) = struct.unpack_from("<I", head, 1)
    if not MIN_PACKET <= length <= max_length:
        raise BcapProtocolError(f"{what}: length field {length} out of range "
                                f"[{MIN_PACKET}, {max_length}]")
    try:
        rest = exactly(length - 5)
    except BcapConnectionError as exc:
        raise BcapProtocolError(f"{what}: truncated: {exc}") from None
    return head + rest


# ---- the client ----------------------------------------------------------------------------
def next_serial(serial: int) -> int:
    return 1 if serial >= 0xFFFF else serial + 1


class BcapClient:
    """One TCP link to a controller's b-CAP server. Calls are serialised (one in flight).

    ``timeout_s`` bounds each wait for a packet: a call that executes longer (a move) must be
    kept alive by the controller's "still executing" packets (ServiceStart's WDT option), and
    no call lasts longer than ``execute_limit_s`` in all.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *,
                 timeout_s: float = DEFAULT_TIMEOUT_S, connect_timeout_s: float | None = None,
                 execute_limit_s: float = 180.0, max_stale_replies: int = 64) -> None:
        self.host, self.port = host, port
        self.timeout_s = timeout_s
        self.connect_timeout_s = timeout_s if connect_timeout_s is None else connect_timeout_s
        self.execute_limit_s = execute_limit_s
        self.max_stale_replies = max_stale_replies
        self.serial = 1
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self.round_trips = 0

    # ---- link ----
    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        with self._lock:
            self._close_locked()
            try:
                sock = socket.create_connection((self.host, self.port),
                                                timeout=self.connect_timeout_s)
            except TimeoutError:
                raise BcapTimeout(f"b-CAP controller {self.host}:{self.port}: no connection "
                                  f"within {self.connect_timeout_s:g} s") from None
            except OSError as exc:
                raise BcapConnectionError(f"b-CAP controller {self.host}:{self.port}: cannot "
                                          f"connect ({exc})") from None
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self.serial = 1

    def reconnect(self) -> None:
        """A fresh link (the controller forgets the old one's service and handles: start the
        service and connect the controller again)."""
        self.connect()

    def close(self) -> None:
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self) -> BcapClient:
        if not self.connected:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- one call ----
    def call(self, func_id: int, args: Sequence[Any] = (), *, what: str = "") -> Any:
        """Send a request, wait for its reply; its first return value (None if none)."""
        name = what or FUNC_NAMES.get(func_id, f"function {func_id}")
        request = encode_packet(0, func_id, args)  # validates the arguments before any I/O
        with self._lock:
            sock = self._sock
            if sock is None:
                raise BcapConnectionError(f"{name}: not connected to b-CAP controller "
                                          f"{self.host}:{self.port}")
            serial = self.serial
            self.serial = next_serial(serial)
            request = request[:5] + struct.pack("<H", serial) + request[7:]
            try:
                try:
                    sock.settimeout(self.timeout_s)
                    sock.sendall(request)
                except TimeoutError:
                    raise BcapTimeout(f"{name}: could not send within {self.timeout_s:g} s") \
                        from None
                except OSError as exc:
                    raise BcapConnectionError(f"{name}: connection to {self.host}:{self.port} "
                                              f"lost ({exc})") from None
                reply = self._await_reply(sock, serial, name)
            except BcapError:
                self._close_locked()  # the stream is out of step: never reuse it
                raise
            self.round_trips += 1
        if failed(reply.code):
            raise BcapHresultError(name, reply.code, _detail(reply.args))
        return reply.args[0] if reply.args else None

    def _await_reply(self, sock: socket.socket, serial: int, name: str) -> Packet:
        start = time.monotonic()
        stale = 0
        while True:
            left = self.execute_limit_s - (time.monotonic() - start)
            if left <= 0:
                raise BcapTimeout(f"{name}: still executing after {self.execute_limit_s:g} s")
            raw = read_packet(sock, min(self.timeout_s, left), what=f"{name} reply")
            packet = decode_packet(raw, what=f"{name} reply")
            if packet.serial != serial:
                stale += 1  # a late answer to an earlier request: skip it, boundedly
                if stale > self.max_stale_replies:
                    raise BcapProtocolError(f"{name}: {stale} replies without serial {serial}")
                continue
            if packet.code == S_EXECUTING:
                continue  # keep-alive: the call runs on; the next wait starts afresh
            return packet

    # ---- the calls the cell needs ----
    def service_start(self, option: str = "") -> None:
        self.call(FuncId.SERVICE_START, [option])

    def service_stop(self) -> None:
        self.call(FuncId.SERVICE_STOP)

    def controller_connect(self, name: str, provider: str, machine: str = "localhost",
                           option: str = "") -> int:
        return _handle(self.call(FuncId.CONTROLLER_CONNECT, [name, provider, machine, option]),
                       "Controller_Connect")

    def controller_disconnect(self, handle: int) -> None:
        self.call(FuncId.CONTROLLER_DISCONNECT, [handle])

    def controller_getrobot(self, handle: int, name: str = "Arm", option: str = "") -> int:
        return _handle(self.call(FuncId.CONTROLLER_GETROBOT, [handle, name, option]),
                       "Controller_GetRobot")

    def controller_execute(self, handle: int, command: str, param: Any = None) -> Any:
        return self.call(FuncId.CONTROLLER_EXECUTE, [handle, command, param],
                         what=f"Controller_Execute({command!r})")

    def robot_execute(self, handle: int, command: str, param: Any = None) -> Any:
        return self.call(FuncId.ROBOT_EXECUTE, [handle, command, param],
                         what=f"Robot_Execute({command!r})")

    def robot_move(self, handle: int, comp: int, pose: Any, option: str = "") -> None:
        self.call(FuncId.ROBOT_MOVE, [handle, comp, pose, option])

    def robot_release(self, handle: int) -> None:
        self.call(FuncId.ROBOT_RELEASE, [handle])


def _handle(value: Any, call: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BcapProtocolError(f"{call}: the reply carries {value!r}, not an object handle")
    return value


def _detail(args: list[Any]) -> str:
    """A failure reply may carry a message (a BSTR) with its HRESULT."""
    return args[0] if args and isinstance(args[0], str) else ""
