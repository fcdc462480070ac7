"""Sans-I/O codec for the Pioneer ARCOS host protocol (P3-AT), both directions.

No I/O happens here (the module never imports `serial`): encoders return `bytes`, and the
incremental parsers are fed bytes and hand back frozen packets or `NEED_DATA`, in the style of
h11. Values are in robot units (mm, mm/s, deg/s, robot position units, decivolts); SI
conversion lives in the driver, keyed by the subclass parameters. Facts and golden byte
vectors: `../shared/notes/p3at-protocol.md`.

Packet: ``FA FB`` header, count byte N (bytes after the count: type/command + data + 2
checksum bytes), body, checksum big-endian. The checksum adds successive byte pairs of the
body as 16-bit words (first byte high), keeps 16 bits, and XORs an odd last byte into the low
byte.

Errors say who is at fault: `P3atLocalProtocolError` (we tried to encode something illegal)
and `P3atRemoteProtocolError` (the peer sent something illegal), from `protocol_errors`. The
CONFIGpac lives in `config_packet` and is re-exported here.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, Generic, TypeVar

from server.drivers.p3at.config_packet import CONFIG_PAC as CONFIG_PAC
from server.drivers.p3at.config_packet import ConfigPacket as ConfigPacket
from server.drivers.p3at.config_packet import decode_config as decode_config
from server.drivers.p3at.config_packet import encode_config_body
from server.drivers.p3at.protocol_errors import ConfigPacketError as ConfigPacketError
from server.drivers.p3at.protocol_errors import P3atLocalProtocolError as P3atLocalProtocolError
from server.drivers.p3at.protocol_errors import P3atProtocolError as P3atProtocolError
from server.drivers.p3at.protocol_errors import (
    P3atRemoteProtocolError as P3atRemoteProtocolError,
)

HEADER: Final = b"\xfa\xfb"
ARG_INT: Final = 0x3B
ARG_NINT: Final = 0x1B
ARG_STR: Final = 0x2B
MAX_SEND_COUNT: Final = 200
MAX_RECV_COUNT: Final = 249
MIN_COUNT: Final = 3
INT_MAX: Final = 32767


class Command(enum.IntEnum):
    """Client command numbers (ARIA `ArCommands.h`)."""

    PULSE = 0  # also SYNC0
    OPEN = 1  # also SYNC1
    CLOSE = 2  # also SYNC2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    CONFIG = 18
    ENCODER = 19
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    VEL2 = 32
    IOREQUEST = 40
    BUMPSTALL = 44
    HOSTBAUD = 50
    E_STOP = 55
    E_STALL = 56
    GYRO = 58
    SIM_EXIT = 239
    BATTEST = 250


SYNC0: Final = 0
SYNC1: Final = 1
SYNC2: Final = 2

# Robot packet types.
SIP_STOPPED: Final = 0x32
SIP_MOVING: Final = 0x33
STANDARD_SIP_TYPES: Final = frozenset({0x30, 0x31, 0x32, 0x33, 0x34})
ENCODER_PAC: Final = 0x90

# FLAGS bits (MAN Table 8).
FLAG_MOTORS_ENABLED: Final = 0x0001
FLAG_SONAR_ARRAYS: Final = 0x001E
FLAG_ESTOP: Final = 0x0020


# --------------------------------------------------------------------------------------------
# Framing and checksum


def checksum(body: bytes) -> int:
    """ARCOS checksum of a packet body (the bytes between the count and the checksum).

    Parameters
    ----------
    body:
        Type/command byte and data.

    Returns
    -------
    int
        16-bit checksum, transmitted high byte first.
    """
    total = 0
    n = len(body)
    for i in range(0, n - 1, 2):
        total = (total + ((body[i] << 8) | body[i + 1])) & 0xFFFF
    if n % 2:
        total ^= body[-1]
    return total


def frame(body: bytes) -> bytes:
    """Wrap a body in header, count and checksum.

    Raises
    ------
    P3atLocalProtocolError
        If the body is empty or the packet would exceed the 200-byte send limit.
    """
    if not body:
        raise P3atLocalProtocolError("a packet body needs at least the command/type byte")
    count = len(body) + 2
    if count > MAX_SEND_COUNT:
        raise P3atLocalProtocolError(f"packet count {count} exceeds the limit {MAX_SEND_COUNT}")
    return HEADER + bytes([count]) + body + checksum(body).to_bytes(2, "big")


def _int_arg(value: int) -> bytes:
    if isinstance(value, bool) or not isinstance(value, int):
        raise P3atLocalProtocolError(f"integer argument expected, got {value!r}")
    if abs(value) > INT_MAX:
        raise P3atLocalProtocolError(f"integer argument {value} outside -32767..32767")
    kind = ARG_NINT if value < 0 else ARG_INT
    return bytes([kind]) + abs(value).to_bytes(2, "little")


def _str_arg(value: str | bytes) -> bytes:
    data = value.encode("latin-1") if isinstance(value, str) else bytes(value)
    if len(data) > 199:
        raise P3atLocalProtocolError(f"string argument of {len(data)} bytes exceeds 199")
    return bytes([ARG_STR, len(data)]) + data


def encode_command(command: int, arg: int | str | bytes | None = None) -> bytes:
    """One client command packet: `command` with no, an integer or a string argument."""
    if not 0 <= int(command) <= 255:
        raise P3atLocalProtocolError(f"command number {command} outside 0..255")
    body = bytes([int(command)])
    if arg is None:
        return frame(body)
    if isinstance(arg, (str, bytes)):
        return frame(body + _str_arg(arg))
    return frame(body + _int_arg(arg))


def encode_sync(n: int) -> bytes:
    """SYNC0, SYNC1 or SYNC2 (byte-identical to PULSE, OPEN and CLOSE)."""
    if n not in (0, 1, 2):
        raise P3atLocalProtocolError(f"SYNC number must be 0, 1 or 2, got {n}")
    return encode_command(n)


def encode_pulse() -> bytes:
    return encode_command(Command.PULSE)


def encode_open() -> bytes:
    return encode_command(Command.OPEN)


def encode_close() -> bytes:
    return encode_command(Command.CLOSE)


def encode_enable(on: bool) -> bytes:
    return encode_command(Command.ENABLE, 1 if on else 0)


def encode_sonar(on: bool) -> bytes:
    return encode_command(Command.SONAR, 1 if on else 0)


def encode_config() -> bytes:
    return encode_command(Command.CONFIG)


def encode_encoder(mode: int) -> bytes:
    """ENCODER: 0 stop, 1 once, 2 continuous ENCODERpac."""
    if mode not in (0, 1, 2):
        raise P3atLocalProtocolError(f"ENCODER mode must be 0, 1 or 2, got {mode}")
    return encode_command(Command.ENCODER, mode)


def encode_vel(mm_s: int) -> bytes:
    """VEL: translational velocity (mm/s, + forward)."""
    return encode_command(Command.VEL, mm_s)


def encode_rvel(deg_s: int) -> bytes:
    """RVEL: rotational velocity (deg/s, + counter-clockwise)."""
    return encode_command(Command.RVEL, deg_s)


def encode_setv(mm_s: int) -> bytes:
    """SETV: maximum translational velocity (mm/s, >= 0)."""
    if mm_s < 0:
        raise P3atLocalProtocolError(f"SETV needs a non-negative speed, got {mm_s}")
    return encode_command(Command.SETV, mm_s)


def encode_setrv(deg_s: int) -> bytes:
    """SETRV: maximum rotational velocity (deg/s, >= 0)."""
    if deg_s < 0:
        raise P3atLocalProtocolError(f"SETRV needs a non-negative rate, got {deg_s}")
    return encode_command(Command.SETRV, deg_s)


def encode_seta(mm_s2: int) -> bytes:
    """SETA: translational acceleration (+) or deceleration (-), mm/s^2."""
    return encode_command(Command.SETA, mm_s2)


def encode_setra(deg_s2: int) -> bytes:
    """SETRA: rotational acceleration (+) or deceleration (-), deg/s^2."""
    return encode_command(Command.SETRA, deg_s2)


def encode_stop() -> bytes:
    return encode_command(Command.STOP)


def encode_estop() -> bytes:
    return encode_command(Command.E_STOP)


def encode_seto() -> bytes:
    return encode_command(Command.SETO)


def vel2_units(left_mm_s: float, right_mm_s: float, divisor: float = 20.0) -> tuple[int, int]:
    """VEL2 wheel bytes: each speed / divisor, rounded, as a signed byte."""
    units = (round(left_mm_s / divisor), round(right_mm_s / divisor))
    for u in units:
        if not -128 <= u <= 127:
            raise P3atLocalProtocolError(f"VEL2 wheel value {u} outside the signed byte range")
    return units


def encode_vel2(left_mm_s: float, right_mm_s: float, *, divisor: float = 20.0) -> bytes:
    """VEL2: independent wheel velocities (mm/s), ARIA style (sign in the argument type).

    The word is ``(left << 8) | (right & 0xFF)`` read as a signed 16-bit integer.
    """
    left, right = vel2_units(left_mm_s, right_mm_s, divisor)
    word = ((left & 0xFF) << 8) | (right & 0xFF)
    signed = word - 0x10000 if word & 0x8000 else word
    if signed == -0x8000:
        raise P3atLocalProtocolError("VEL2 word -32768 cannot be sent as an ARCOS integer")
    return encode_command(Command.VEL2, signed)


def decode_vel2_word(arg: int) -> tuple[int, int]:
    """VEL2 argument -> (left, right) signed byte units; accepts both wire encodings."""
    word = arg & 0xFFFF
    left = (word >> 8) & 0xFF
    right = word & 0xFF
    return (left - 256 if left > 127 else left, right - 256 if right > 127 else right)


# --------------------------------------------------------------------------------------------
# Packets


@dataclass(frozen=True, slots=True)
class RawPacket:
    """A framed packet with a valid checksum: `body` = type/command byte + data."""

    body: bytes

    @property
    def type(self) -> int:
        return self.body[0]


@dataclass(frozen=True, slots=True)
class SyncReply:
    """Robot reply to SYNC0/1/2; SYNC2 carries name, class and subclass."""

    sync: int
    name: str = ""
    robot_class: str = ""
    subclass: str = ""


@dataclass(frozen=True, slots=True)
class SonarReading:
    number: int
    range_raw: int


@dataclass(frozen=True, slots=True)
class StandardSip:
    """A Standard Server Information Packet, in robot units.

    Optional tail fields are None when the robot did not send them (decode by length: they
    are a prefix of grip_state ... flags3, as ARIA reads them). `uc_time_us` is the
    controller's clock (us, u32), `flags3` a further flag word (u32); `extra` holds bytes
    after the last known field.
    """

    type: int
    xpos: int
    ypos: int
    thpos: int
    left_vel: int
    right_vel: int
    battery_dv: int
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonar: tuple[SonarReading, ...] = ()
    grip_state: int | None = None
    anport: int | None = None
    analog: int | None = None
    digin: int | None = None
    digout: int | None = None
    battery_x10: int | None = None
    charge_state: int | None = None
    rotvel: int | None = None
    fault_flags: int | None = None
    latvel: int | None = None
    temperature: int | None = None
    state_of_charge: int | None = None
    uc_time_us: int | None = None
    flags3: int | None = None
    extra: bytes = b""

    @property
    def moving(self) -> bool:
        return self.type == SIP_MOVING

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & FLAG_MOTORS_ENABLED)

    @property
    def estop_pressed(self) -> bool:
        return bool(self.flags & FLAG_ESTOP)

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def bumpers(self) -> int:
        """14 bumper bits: first set in bits 0-6, second set in bits 7-13."""
        return ((self.stall_bumpers >> 1) & 0x7F) | (((self.stall_bumpers >> 9) & 0x7F) << 7)

    @property
    def battery_decivolts(self) -> int:
        """Battery in decivolts, from BATTERYX10 when present."""
        return self.battery_x10 if self.battery_x10 is not None else self.battery_dv


@dataclass(frozen=True, slots=True)
class EncoderPacket:
    """ENCODERpac (type 0x90): raw left and right encoder ticks (s32)."""

    left_ticks: int
    right_ticks: int


@dataclass(frozen=True, slots=True)
class UnknownPacket:
    type: int
    body: bytes


RobotPacket = SyncReply | StandardSip | ConfigPacket | EncoderPacket | UnknownPacket


@dataclass(frozen=True, slots=True)
class ClientCommand:
    """A decoded client command: number and argument (int, str bytes, or None)."""

    command: int
    arg: int | bytes | None = None

    @property
    def int_arg(self) -> int:
        if not isinstance(self.arg, int):
            raise P3atRemoteProtocolError(f"command {self.command} needs an integer argument")
        return self.arg

    @property
    def name(self) -> str:
        try:
            return Command(self.command).name
        except ValueError:
            return f"CMD{self.command}"


class _NeedData:
    def __repr__(self) -> str:
        return "NEED_DATA"


NEED_DATA: Final = _NeedData()
NeedData = _NeedData  # the type of NEED_DATA, for isinstance checks


# --------------------------------------------------------------------------------------------
# Decoders


class _Reader:
    """Little-endian cursor over a body; `remaining` says how many bytes are left."""

    def __init__(self, data: bytes, pos: int = 0) -> None:
        self.data = data
        self.pos = pos

    @property
    def remaining(self) -> int:
        return len(self.data) - self.pos

    def take(self, fmt: str) -> int:
        size = struct.calcsize(fmt)
        if self.remaining < size:
            raise P3atRemoteProtocolError("packet ends in the middle of a field")
        (value,) = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return int(value)

    def opt(self, fmt: str) -> int | None:
        return self.take(fmt) if self.remaining >= struct.calcsize(fmt) else None

    def cstring(self) -> str:
        end = self.data.find(b"\x00", self.pos)
        if end < 0:
            end = len(self.data)
        text = self.data[self.pos : end].decode("latin-1")
        self.pos = min(end + 1, len(self.data))
        return text


_TAIL_FIELDS: Final = (
    ("grip_state", "B"),
    ("anport", "B"),
    ("analog", "B"),
    ("digin", "B"),
    ("digout", "B"),
    ("battery_x10", "H"),
    ("charge_state", "B"),
    ("rotvel", "h"),
    ("fault_flags", "H"),
    ("latvel", "h"),
    ("temperature", "b"),
    ("state_of_charge", "B"),
    ("uc_time_us", "I"),
    ("flags3", "I"),
)


STANDARD_SIP_MIN_BODY: Final = 20


def decode_standard_sip(body: bytes) -> StandardSip:
    """Decode a Standard SIP body by length (optional tail fields may be absent)."""
    if len(body) < STANDARD_SIP_MIN_BODY:
        raise P3atRemoteProtocolError(
            f"Standard SIP body of {len(body)} bytes is shorter than {STANDARD_SIP_MIN_BODY}"
        )
    r = _Reader(body, 1)
    xpos, ypos, thpos = r.take("H"), r.take("H"), r.take("h")
    left_vel, right_vel, battery = r.take("h"), r.take("h"), r.take("B")
    stall, control, flags, compass = r.take("H"), r.take("h"), r.take("H"), r.take("B")
    n_sonar = r.take("B")
    if r.remaining < 3 * n_sonar:
        raise P3atRemoteProtocolError(f"SIP announces {n_sonar} sonar readings but is too short")
    sonar = tuple(SonarReading(r.take("B"), r.take("H")) for _ in range(n_sonar))
    tail: dict[str, Any] = {}
    for name, fmt in _TAIL_FIELDS:
        value = r.opt(fmt)
        if value is None:  # not carried in full: this field and the rest are absent
            break
        tail[name] = value
    return StandardSip(
        body[0],
        xpos,
        ypos,
        thpos,
        left_vel,
        right_vel,
        battery,
        stall,
        control,
        flags,
        compass,
        sonar,
        extra=body[r.pos :],
        **tail,
    )


def decode_robot_packet(body: bytes) -> RobotPacket:
    """Decode one robot->host packet body (type byte first)."""
    kind = body[0]
    if kind in (SYNC0, SYNC1):
        return SyncReply(kind)
    if kind == SYNC2:
        r = _Reader(body, 1)
        if r.remaining == 0:
            return SyncReply(SYNC2)
        return SyncReply(SYNC2, r.cstring(), r.cstring(), r.cstring())
    if kind in STANDARD_SIP_TYPES:
        return decode_standard_sip(body)
    if kind == CONFIG_PAC:
        return decode_config(body)
    if kind == ENCODER_PAC:
        if len(body) < 9:
            raise P3atRemoteProtocolError("ENCODER packet shorter than 9 bytes")
        left, right = struct.unpack_from("<ii", body, 1)
        return EncoderPacket(left, right)
    return UnknownPacket(kind, body)


def decode_client_command(body: bytes) -> ClientCommand:
    """Decode one host->robot command body (what a robot, or the simulated robot, receives)."""
    command = body[0]
    if len(body) == 1:
        return ClientCommand(command)
    kind = body[1]
    if kind in (ARG_INT, ARG_NINT):
        if len(body) < 4:
            raise P3atRemoteProtocolError(f"command {command}: integer argument is truncated")
        magnitude = int.from_bytes(body[2:4], "little")
        return ClientCommand(command, -magnitude if kind == ARG_NINT else magnitude)
    if kind == ARG_STR:
        if len(body) < 3 or len(body) < 3 + body[2]:
            raise P3atRemoteProtocolError(f"command {command}: string argument is truncated")
        return ClientCommand(command, bytes(body[3 : 3 + body[2]]))
    raise P3atRemoteProtocolError(f"command {command}: unknown argument type 0x{kind:02X}")


# --------------------------------------------------------------------------------------------
# Incremental framing


@dataclass(slots=True)
class ParserStats:
    """Counters of what the framer had to throw away."""

    packets: int = 0
    dropped_bytes: int = 0
    bad_checksums: int = 0
    bad_counts: int = 0
    malformed: int = 0


class PacketFramer:
    """Incremental framer: feed bytes, get checksum-valid `RawPacket`s.

    Hunts for ``FA FB``; skips a header whose count is impossible (< 3 or > 249) or whose
    checksum fails, advancing by one byte so that a real packet hidden behind garbage is still
    found. Counts everything it drops in `stats`.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = ParserStats()

    def feed(self, data: bytes) -> None:
        self._buf += data

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def next_raw(self) -> RawPacket | _NeedData:
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == HEADER[:1] else 0
                self.stats.dropped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return NEED_DATA
            if start:
                self.stats.dropped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                return NEED_DATA
            count = buf[2]
            if count < MIN_COUNT or count > MAX_RECV_COUNT:
                self.stats.bad_counts += 1
                self.stats.dropped_bytes += 1
                del buf[:1]
                continue
            if len(buf) < 3 + count:
                return NEED_DATA
            body = bytes(buf[3 : 3 + count - 2])
            sent = int.from_bytes(buf[1 + count : 3 + count], "big")
            if checksum(body) != sent:
                self.stats.bad_checksums += 1
                self.stats.dropped_bytes += 1
                del buf[:1]
                continue
            del buf[: 3 + count]
            self.stats.packets += 1
            return RawPacket(body)


_Decoded = TypeVar("_Decoded")


class _DecodingParser(Generic[_Decoded]):
    """Framing + decoding shared by `SipParser` and `CommandParser`.

    Parameters
    ----------
    strict:
        If True, a checksum-valid but malformed packet raises `P3atRemoteProtocolError`;
        otherwise it is dropped and counted in `stats.malformed`.
    """

    def __init__(self, decode: Callable[[bytes], _Decoded], *, strict: bool = False) -> None:
        self._framer = PacketFramer()
        self._decode = decode
        self.strict = strict

    @property
    def stats(self) -> ParserStats:
        return self._framer.stats

    def feed(self, data: bytes) -> None:
        self._framer.feed(data)

    def _next(self) -> _Decoded | _NeedData:
        while True:
            raw = self._framer.next_raw()
            if isinstance(raw, _NeedData):
                return raw
            try:
                return self._decode(raw.body)
            except P3atRemoteProtocolError:
                self.stats.malformed += 1
                if self.strict:
                    raise

    def _all(self) -> list[_Decoded]:
        out: list[_Decoded] = []
        while not isinstance(item := self._next(), _NeedData):
            out.append(item)
        return out


class SipParser(_DecodingParser[RobotPacket]):
    """Incremental robot->host parser: `feed(bytes)`, then `next_packet()` until `NEED_DATA`.

    With `strict=True` a checksum-valid but malformed packet raises
    `P3atRemoteProtocolError`; otherwise it is dropped and counted in `stats.malformed`.
    """

    def __init__(self, *, strict: bool = False) -> None:
        super().__init__(decode_robot_packet, strict=strict)

    def next_packet(self) -> RobotPacket | _NeedData:
        return self._next()

    def packets(self) -> list[RobotPacket]:
        """Every complete packet currently buffered."""
        return self._all()


class CommandParser(_DecodingParser[ClientCommand]):
    """Incremental host->robot parser (used by the simulated robot), like `SipParser`."""

    def __init__(self, *, strict: bool = False) -> None:
        super().__init__(decode_client_command, strict=strict)

    def next_command(self) -> ClientCommand | _NeedData:
        return self._next()

    def commands(self) -> list[ClientCommand]:
        """Every complete command currently buffered."""
        return self._all()


# --------------------------------------------------------------------------------------------
# Robot-side encoders (the simulated robot)


def _cstr(text: str) -> bytes:
    data = text.encode("latin-1")
    if b"\x00" in data:
        raise P3atLocalProtocolError(f"string {text!r} contains NUL")
    return data + b"\x00"


def encode_sync_reply(reply: SyncReply) -> bytes:
    """A robot's reply to SYNC0/1 (echo) or SYNC2 (name, class, subclass)."""
    if reply.sync in (SYNC0, SYNC1):
        return frame(bytes([reply.sync]))
    if reply.sync == SYNC2:
        return frame(
            bytes([SYNC2]) + _cstr(reply.name) + _cstr(reply.robot_class) + _cstr(reply.subclass)
        )
    raise P3atLocalProtocolError(f"SYNC number must be 0, 1 or 2, got {reply.sync}")


def _pack(fmt: str, value: int, name: str) -> bytes:
    try:
        return struct.pack("<" + fmt, value)
    except struct.error as error:
        raise P3atLocalProtocolError(f"SIP field {name}={value} does not fit '{fmt}'") from error


def encode_standard_sip(sip: StandardSip) -> bytes:
    """Encode a Standard SIP; tail fields are written up to the first one that is None."""
    if sip.type not in STANDARD_SIP_TYPES:
        raise P3atLocalProtocolError(f"Standard SIP type must be 0x30..0x34, got {sip.type:#x}")
    out = bytearray([sip.type])
    for name, fmt in (
        ("xpos", "H"),
        ("ypos", "H"),
        ("thpos", "h"),
        ("left_vel", "h"),
        ("right_vel", "h"),
        ("battery_dv", "B"),
        ("stall_bumpers", "H"),
        ("control", "h"),
        ("flags", "H"),
        ("compass", "B"),
    ):
        out += _pack(fmt, getattr(sip, name), name)
    out += _pack("B", len(sip.sonar), "sonar count")
    for reading in sip.sonar:
        out += _pack("B", reading.number, "sonar number") + _pack("H", reading.range_raw, "range")
    for name, fmt in _TAIL_FIELDS:
        value = getattr(sip, name)
        if value is None:
            break
        out += _pack(fmt, value, name)
    else:
        out += sip.extra
    return frame(bytes(out))


def encode_encoder_packet(packet: EncoderPacket) -> bytes:
    try:
        data = struct.pack("<ii", packet.left_ticks, packet.right_ticks)
    except struct.error as error:
        raise P3atLocalProtocolError("encoder ticks do not fit s32") from error
    return frame(bytes([ENCODER_PAC]) + data)


def encode_config_packet(packet: ConfigPacket) -> bytes:
    """A framed CONFIGpac: every field up to the first unset one (see `config_packet`)."""
    return frame(encode_config_body(packet))
