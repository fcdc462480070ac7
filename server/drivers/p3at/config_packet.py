"""The CONFIGpac (type 0x20): every field ARIA's `ArRobotConfigPacketReader` reads, by length.

Field order and widths are those of `../shared/notes/p3at-protocol.md` section 8 (67 fields,
ARIA's order; ``str`` = NUL-terminated latin-1, integers little-endian). Older firmware ends
the packet after an earlier field: a field the packet does not carry decodes to None
(unknown), never to 0. A packet that ends *inside* a field, or a string without its NUL, cannot
be parsed and raises `ConfigPacketError`. Bytes after the last known field (newer firmware)
are kept in `ConfigPacket.extra`.

Sans-I/O like `protocol`: the body (type byte first) in, a frozen `ConfigPacket` out, and back.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Final

from server.drivers.p3at.protocol_errors import ConfigPacketError, P3atLocalProtocolError

CONFIG_PAC: Final = 0x20
STR: Final = "str"

# (attribute, struct format or STR), in wire order.
CONFIG_FIELDS: Final[tuple[tuple[str, str], ...]] = (
    ("robot_type", STR),
    ("subtype", STR),
    ("serial_number", STR),
    ("four_mots", "B"),
    ("rot_vel_top", "H"),
    ("trans_vel_top", "H"),
    ("rot_acc_top", "H"),
    ("trans_acc_top", "H"),
    ("pwm_max", "H"),
    ("name", STR),
    ("sip_cycle_ms", "B"),
    ("host_baud", "B"),
    ("aux1_baud", "B"),
    ("has_gripper", "H"),
    ("front_sonar", "H"),
    ("rear_sonar", "B"),
    ("low_battery", "H"),
    ("rev_count", "H"),
    ("watchdog_ms", "H"),
    ("normal_mpacs", "B"),
    ("stall_val", "H"),
    ("stall_count", "H"),
    ("joy_vel", "H"),
    ("joy_rot_vel", "H"),
    ("rot_vel_max", "H"),
    ("trans_vel_max", "H"),
    ("rot_accel", "H"),
    ("rot_decel", "H"),
    ("rot_kp", "H"),
    ("rot_kv", "H"),
    ("rot_ki", "H"),
    ("trans_accel", "H"),
    ("trans_decel", "H"),
    ("trans_kp", "H"),
    ("trans_kv", "H"),
    ("trans_ki", "H"),
    ("front_bumps", "B"),
    ("rear_bumps", "B"),
    ("charger", "B"),
    ("sonar_cycle", "B"),
    ("auto_baud", "B"),
    ("gyro_type", "B"),
    ("drift_factor", "h"),
    ("aux2_baud", "B"),
    ("aux3_baud", "B"),
    ("ticks_mm", "H"),
    ("shutdown_voltage", "H"),
    ("firmware_version", STR),
    ("gyro_cw", "H"),
    ("gyro_ccw", "H"),
    ("kinematics_delay", "B"),
    ("lat_vel_top", "H"),
    ("lat_accel_top", "H"),
    ("lat_vel_max", "H"),
    ("lat_accel", "H"),
    ("lat_decel", "H"),
    ("powerbot_charge_threshold", "H"),
    ("pdb_port", "B"),
    ("gyro_rate_limit", "H"),
    ("high_temperature_shutdown", "b"),
    ("power_bits", "H"),
    ("battery_type", "B"),
    ("state_of_charge_low", "H"),
    ("state_of_charge_shutdown", "H"),
    ("firmware_bootloader_version", STR),
    ("config_flags", "I"),
    ("gyro_fw_version", "h"),
)


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """A decoded CONFIGpac, in robot units; None = the packet did not carry the field.

    Units (ARCOS): velocities mm/s (``trans_*``, ``lat_*``) and deg/s (``rot_*``);
    accelerations mm/s^2 and deg/s^2; ``*_top`` are the unsettable maxima, ``*_max`` /
    ``*_accel`` / ``*_decel`` the current (settable) values; ``sip_cycle_ms``,
    ``watchdog_ms`` and ``kinematics_delay`` ms; ``low_battery`` and ``shutdown_voltage``
    decivolts; ``high_temperature_shutdown`` deg C; ``state_of_charge_*`` percent;
    ``ticks_mm`` encoder ticks per mm; baud fields are HOSTBAUD codes (0 = 9600 ...
    4 = 115200); ``auto_baud`` 2 = auto-baud implemented. `extra` holds bytes after the
    last known field.
    """

    robot_type: str | None = None
    subtype: str | None = None
    serial_number: str | None = None
    four_mots: int | None = None
    rot_vel_top: int | None = None
    trans_vel_top: int | None = None
    rot_acc_top: int | None = None
    trans_acc_top: int | None = None
    pwm_max: int | None = None
    name: str | None = None
    sip_cycle_ms: int | None = None
    host_baud: int | None = None
    aux1_baud: int | None = None
    has_gripper: int | None = None
    front_sonar: int | None = None
    rear_sonar: int | None = None
    low_battery: int | None = None
    rev_count: int | None = None
    watchdog_ms: int | None = None
    normal_mpacs: int | None = None
    stall_val: int | None = None
    stall_count: int | None = None
    joy_vel: int | None = None
    joy_rot_vel: int | None = None
    rot_vel_max: int | None = None
    trans_vel_max: int | None = None
    rot_accel: int | None = None
    rot_decel: int | None = None
    rot_kp: int | None = None
    rot_kv: int | None = None
    rot_ki: int | None = None
    trans_accel: int | None = None
    trans_decel: int | None = None
    trans_kp: int | None = None
    trans_kv: int | None = None
    trans_ki: int | None = None
    front_bumps: int | None = None
    rear_bumps: int | None = None
    charger: int | None = None
    sonar_cycle: int | None = None
    auto_baud: int | None = None
    gyro_type: int | None = None
    drift_factor: int | None = None
    aux2_baud: int | None = None
    aux3_baud: int | None = None
    ticks_mm: int | None = None
    shutdown_voltage: int | None = None
    firmware_version: str | None = None
    gyro_cw: int | None = None
    gyro_ccw: int | None = None
    kinematics_delay: int | None = None
    lat_vel_top: int | None = None
    lat_accel_top: int | None = None
    lat_vel_max: int | None = None
    lat_accel: int | None = None
    lat_decel: int | None = None
    powerbot_charge_threshold: int | None = None
    pdb_port: int | None = None
    gyro_rate_limit: int | None = None
    high_temperature_shutdown: int | None = None
    power_bits: int | None = None
    battery_type: int | None = None
    state_of_charge_low: int | None = None
    state_of_charge_shutdown: int | None = None
    firmware_bootloader_version: str | None = None
    config_flags: int | None = None
    gyro_fw_version: int | None = None
    extra: bytes = b""

    @property
    def field_count(self) -> int:
        """How many of the 67 fields the packet carried (they are always a prefix)."""
        return sum(getattr(self, name) is not None for name, _ in CONFIG_FIELDS)


def decode_config(body: bytes) -> ConfigPacket:
    """Decode a CONFIGpac body (type byte first), field by field, by length.

    Raises
    ------
    ConfigPacketError
        If the body is not a CONFIGpac, ends inside a field, or has a string field without
        its NUL terminator.
    """
    if not body or body[0] != CONFIG_PAC:
        raise ConfigPacketError(f"not a CONFIGpac: type {body[:1].hex() or 'missing'}")
    values: dict[str, str | int] = {}
    pos = 1
    for index, (name, fmt) in enumerate(CONFIG_FIELDS, start=1):
        if pos == len(body):
            break  # older firmware: this field and the rest are unknown
        if fmt == STR:
            end = body.find(b"\x00", pos)
            if end < 0:
                raise ConfigPacketError(
                    f"CONFIGpac field {index} ({name}) is a string without its NUL terminator"
                )
            values[name] = body[pos:end].decode("latin-1")
            pos = end + 1
            continue
        size = struct.calcsize(fmt)
        if pos + size > len(body):
            raise ConfigPacketError(
                f"CONFIGpac ends inside field {index} ({name}): {len(body) - pos} of {size} bytes"
            )
        (values[name],) = struct.unpack_from("<" + fmt, body, pos)
        pos += size
    return ConfigPacket(**values, extra=body[pos:])  # type: ignore[arg-type]


def encode_config_body(packet: ConfigPacket) -> bytes:
    """A CONFIGpac body (type byte first): the fields up to the first None, then `extra`.

    Raises
    ------
    P3atLocalProtocolError
        If a value does not fit its width, a string holds a NUL, or a field is set after an
        unset one (a packet can only end early, never skip a field).
    """
    out = bytearray([CONFIG_PAC])
    ended_at: str | None = None
    for name, fmt in CONFIG_FIELDS:
        value = getattr(packet, name)
        if value is None:
            ended_at = ended_at or name
            continue
        if ended_at is not None:
            raise P3atLocalProtocolError(
                f"CONFIGpac field {name} is set but the earlier field {ended_at} is not"
            )
        out += _encode_field(name, fmt, value)
    if ended_at is None:
        out += packet.extra
    elif packet.extra:
        raise P3atLocalProtocolError(f"CONFIGpac extra bytes after the unset field {ended_at}")
    return bytes(out)


def _encode_field(name: str, fmt: str, value: str | int) -> bytes:
    if fmt == STR:
        data = str(value).encode("latin-1")
        if b"\x00" in data:
            raise P3atLocalProtocolError(f"CONFIGpac string {name}={value!r} contains NUL")
        return data + b"\x00"
    try:
        return struct.pack("<" + fmt, value)
    except struct.error as error:
        raise P3atLocalProtocolError(
            f"CONFIGpac field {name}={value!r} does not fit '{fmt}'"
        ) from error


def describe_config(packet: ConfigPacket) -> str:
    """One log line of what a robot reported: identity and the motion-relevant fields.

    Unknown fields print as ``?``.
    """

    def v(value: str | int | None) -> str:
        return "?" if value is None else str(value)

    c = packet
    return (
        f"{v(c.robot_type)}/{v(c.subtype)} serial {v(c.serial_number)} name {v(c.name)} "
        f"firmware {v(c.firmware_version)}: "
        f"TransVelMax {v(c.trans_vel_max)} mm/s (top {v(c.trans_vel_top)}), "
        f"RotVelMax {v(c.rot_vel_max)} deg/s (top {v(c.rot_vel_top)}), "
        f"TransAccel {v(c.trans_accel)} / TransDecel {v(c.trans_decel)} mm/s^2 "
        f"(top {v(c.trans_acc_top)}), "
        f"RotAccel {v(c.rot_accel)} / RotDecel {v(c.rot_decel)} deg/s^2 "
        f"(top {v(c.rot_acc_top)}), "
        f"SipCycle {v(c.sip_cycle_ms)} ms, Watchdog {v(c.watchdog_ms)} ms, "
        f"AutoBaud {v(c.auto_baud)}, HostBaud {v(c.host_baud)} "
        f"({c.field_count} of {len(CONFIG_FIELDS)} fields)"
    )
