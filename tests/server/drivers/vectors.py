"""Golden ARCOS byte vectors from ../shared/notes/p3at-protocol.md (captured on AMRISim)."""

from __future__ import annotations

SYNC2_REPLY = bytes.fromhex(
    "FA FB 18 02 41 4D 52 49 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 33 61 74 00 E7 BA"
)
SIP_IDLE = bytes.fromhex(
    "FA FB 26 32 00 00 00 00 00 00 00 00 00 00 82 00 00 00 00 01 00 00 00 00 00 00 "
    "FF FF 82 00 00 00 00 00 00 00 00 81 00 B5 03"
)
SIP_MOVING = bytes.fromhex(
    "FA FB 26 32 66 03 00 00 00 00 2C 01 2C 01 82 00 00 00 00 01 00 00 00 00 00 00 "
    "FF FF 82 00 00 00 00 00 00 00 00 81 00 BA C1"
)
VEL2_RAW_TWOS_COMPLEMENT = bytes.fromhex("FA FB 06 20 3B 0A F6 2B 31")

# A full CONFIGpac, field by field, from the notes' section 8 table (ARIA's order and widths):
# (notes' field name, width, value). Values are those of a plausible P3-AT; signed fields
# carry negative values so that a signedness error shows.
CONFIG_TABLE: tuple[tuple[str, str, str | int], ...] = (
    ("Type", "str", "Pioneer"),
    ("Subtype", "str", "p3at"),
    ("SerialNumber", "str", "AT0123"),
    ("4Mots", "u8", 1),
    ("RotVelTop", "u16", 300),
    ("TransVelTop", "u16", 1200),
    ("RotAccTop", "u16", 400),
    ("TransAccTop", "u16", 2000),
    ("PwmMax", "u16", 1000),
    ("Name", "str", "PIONEER_AT"),
    ("SipCycle", "u8", 100),
    ("HostBaud", "u8", 2),
    ("Aux1Baud", "u8", 1),
    ("HasGripper", "u16", 0),
    ("FrontSonar", "u16", 1),
    ("RearSonar", "u8", 1),
    ("LowBattery", "u16", 115),
    ("RevCount", "u16", 16570),
    ("Watchdog", "u16", 2000),
    ("NormalMPacs", "u8", 0),
    ("StallVal", "u16", 400),
    ("StallCount", "u16", 200),
    ("JoyVel", "u16", 300),
    ("JoyRotVel", "u16", 50),
    ("RotVelMax", "u16", 120),
    ("TransVelMax", "u16", 700),
    ("RotAccel", "u16", 110),
    ("RotDecel", "u16", 130),
    ("RotKP", "u16", 40),
    ("RotKV", "u16", 30),
    ("RotKI", "u16", 5),
    ("TransAccel", "u16", 250),
    ("TransDecel", "u16", 550),
    ("TransKP", "u16", 45),
    ("TransKV", "u16", 25),
    ("TransKI", "u16", 6),
    ("FrontBumps", "u8", 5),
    ("RearBumps", "u8", 5),
    ("Charger", "u8", 0),
    ("SonarCycle", "u8", 40),
    ("AutoBaud", "u8", 2),
    ("GyroType", "u8", 1),
    ("DriftFactor", "s16", -12),
    ("Aux2Baud", "u8", 3),
    ("Aux3Baud", "u8", 4),
    ("TicksMM", "u16", 128),
    ("ShutdownVoltage", "u16", 105),
    ("FirmwareVersion", "str", "AROS 1.9"),
    ("GyroCW", "u16", 500),
    ("GyroCCW", "u16", 510),
    ("KinematicsDelay", "u8", 15),
    ("LatVelTop", "u16", 0),
    ("LatAccelTop", "u16", 0),
    ("LatVelMax", "u16", 0),
    ("LatAccel", "u16", 0),
    ("LatDecel", "u16", 0),
    ("PowerbotChargeThreshold", "u16", 0),
    ("PDBPort", "u8", 0),
    ("GyroRateLimit", "u16", 300),
    ("HighTemperatureShutdown", "s8", -5),
    ("PowerBits", "u16", 0x8001),
    ("BatteryType", "u8", 0),
    ("StateOfChargeLow", "u16", 20),
    ("StateOfChargeShutdown", "u16", 5),
    ("FirmwareBootloaderVersion", "str", "BL 2.0"),
    ("ConfigFlags", "u32", 0x80000009),
    ("GyroFWVersion", "s16", -3),
)

# The decoder's attribute for each row of the notes' table, in the table's order.
CONFIG_ATTRIBUTES = (
    "robot_type", "subtype", "serial_number", "four_mots", "rot_vel_top", "trans_vel_top",
    "rot_acc_top", "trans_acc_top", "pwm_max", "name", "sip_cycle_ms", "host_baud",
    "aux1_baud", "has_gripper", "front_sonar", "rear_sonar", "low_battery", "rev_count",
    "watchdog_ms", "normal_mpacs", "stall_val", "stall_count", "joy_vel", "joy_rot_vel",
    "rot_vel_max", "trans_vel_max", "rot_accel", "rot_decel", "rot_kp", "rot_kv", "rot_ki",
    "trans_accel", "trans_decel", "trans_kp", "trans_kv", "trans_ki", "front_bumps",
    "rear_bumps", "charger", "sonar_cycle", "auto_baud", "gyro_type", "drift_factor",
    "aux2_baud", "aux3_baud", "ticks_mm", "shutdown_voltage", "firmware_version", "gyro_cw",
    "gyro_ccw", "kinematics_delay", "lat_vel_top", "lat_accel_top", "lat_vel_max",
    "lat_accel", "lat_decel", "powerbot_charge_threshold", "pdb_port", "gyro_rate_limit",
    "high_temperature_shutdown", "power_bits", "battery_type", "state_of_charge_low",
    "state_of_charge_shutdown", "firmware_bootloader_version", "config_flags",
    "gyro_fw_version",
)  # fmt: skip

_WIDTHS = {
    "u8": (1, False),
    "s8": (1, True),
    "u16": (2, False),
    "s16": (2, True),
    "u32": (4, False),
}


def config_field_bytes(width: str, value: str | int) -> bytes:
    """One CONFIGpac field as the notes define it: NUL-terminated string, or LE integer."""
    if width == "str":
        assert isinstance(value, str)
        return value.encode("latin-1") + b"\x00"
    assert isinstance(value, int)
    size, signed = _WIDTHS[width]
    return value.to_bytes(size, "little", signed=signed)


def read_config_by_table(body: bytes) -> dict[str, str | int]:
    """An independent reader of a CONFIGpac body (type byte first), following the notes'
    widths: {notes' field name: value} for every field the body carries."""
    assert body[0] == 0x20
    out: dict[str, str | int] = {}
    pos = 1
    for name, width, _ in CONFIG_TABLE:
        if pos >= len(body):
            break
        if width == "str":
            end = body.index(b"\x00", pos)
            out[name] = body[pos:end].decode("latin-1")
            pos = end + 1
        else:
            size, signed = _WIDTHS[width]
            out[name] = int.from_bytes(body[pos : pos + size], "little", signed=signed)
            pos += size
    assert pos == len(body), "bytes left over after the last field of the table"
    return out


def arcos_frame(body: bytes) -> bytes:
    """Header, count, body and checksum per the notes' section 3 (independent of the codec)."""
    total = 0
    for i in range(0, len(body) - 1, 2):
        total = (total + (body[i] << 8 | body[i + 1])) & 0xFFFF
    if len(body) % 2:
        total ^= body[-1]
    return b"\xfa\xfb" + bytes([len(body) + 2]) + body + total.to_bytes(2, "big")


CONFIG_BODY = bytes([0x20]) + b"".join(config_field_bytes(w, v) for _, w, v in CONFIG_TABLE)
CONFIG_PACKET = arcos_frame(CONFIG_BODY)
