"""The CONFIGpac decoder against a packet built field by field from the notes' table.

The vector (`vectors.CONFIG_TABLE`) is packed and framed by the test's own code, from the
widths of `../shared/notes/p3at-protocol.md` section 8, never by the project's encoder.
"""

from __future__ import annotations

from dataclasses import fields

import pytest

from server.drivers.p3at import protocol as p
from server.drivers.p3at.config_packet import CONFIG_FIELDS, describe_config
from server.drivers.p3at.driver import P3atRobot
from server.drivers.p3at.params import params_for_subclass
from tests.server.drivers.vectors import (
    CONFIG_ATTRIBUTES,
    CONFIG_BODY,
    CONFIG_PACKET,
    CONFIG_TABLE,
    arcos_frame,
    config_field_bytes,
)

EXPECTED = {
    attr: value for attr, (_, _, value) in zip(CONFIG_ATTRIBUTES, CONFIG_TABLE, strict=True)
}

# Body length after each field: FIELD_ENDS[k] = bytes of the type byte and the first k fields.
FIELD_ENDS = [1]
for _, _width, _value in CONFIG_TABLE:
    FIELD_ENDS.append(FIELD_ENDS[-1] + len(config_field_bytes(_width, _value)))


def test_the_table_has_every_field_of_the_notes_in_the_decoders_order() -> None:
    assert len(CONFIG_TABLE) == 67 and FIELD_ENDS[-1] == len(CONFIG_BODY)
    assert [name for name, _ in CONFIG_FIELDS] == list(CONFIG_ATTRIBUTES)
    assert [f.name for f in fields(p.ConfigPacket)] == [*CONFIG_ATTRIBUTES, "extra"]


def test_full_packet_decodes_every_field_to_its_value() -> None:
    config = p.decode_config(CONFIG_BODY)
    assert {attr: getattr(config, attr) for attr in CONFIG_ATTRIBUTES} == EXPECTED
    assert config.field_count == 67 and config.extra == b""
    # The fields the issue named: two-byte HasGripper/FrontSonar keep everything after aligned.
    assert (config.has_gripper, config.front_sonar, config.rear_sonar) == (0, 1, 1)
    assert (config.low_battery, config.rev_count, config.watchdog_ms) == (115, 16570, 2000)
    assert (config.trans_vel_max, config.rot_vel_max) == (700, 120)
    assert (config.drift_factor, config.high_temperature_shutdown) == (-12, -5)
    assert (config.config_flags, config.gyro_fw_version) == (0x80000009, -3)


def test_full_packet_through_the_parser_and_back_byte_exact() -> None:
    parser = p.SipParser(strict=True)
    parser.feed(CONFIG_PACKET)
    config = parser.next_packet()
    assert isinstance(config, p.ConfigPacket)
    assert config == p.ConfigPacket(**EXPECTED)  # type: ignore[arg-type]
    assert p.encode_config_packet(config) == CONFIG_PACKET


@pytest.mark.parametrize("carried", range(68))
def test_a_packet_ending_after_a_field_leaves_the_rest_unknown(carried: int) -> None:
    config = p.decode_config(CONFIG_BODY[: FIELD_ENDS[carried]])
    got = {attr: getattr(config, attr) for attr in CONFIG_ATTRIBUTES}
    assert got == {
        a: (EXPECTED[a] if i < carried else None) for i, a in enumerate(CONFIG_ATTRIBUTES)
    }
    assert config.field_count == carried
    assert p.encode_config_packet(config) == arcos_frame(CONFIG_BODY[: FIELD_ENDS[carried]])


def test_the_old_53_byte_packet_of_the_issue_is_unknown_after_watchdog() -> None:
    # Old firmware (and the old simulated robot) stopped after Watchdog, field 19.
    config = p.decode_config(CONFIG_BODY[: FIELD_ENDS[19]])
    assert config.watchdog_ms == 2000
    assert config.trans_vel_max is None and config.rot_vel_max is None
    assert config.trans_accel is None and config.normal_mpacs is None


def test_a_packet_ending_inside_a_field_cannot_be_parsed() -> None:
    inside = [n for n in range(1, len(CONFIG_BODY)) if n not in FIELD_ENDS]
    assert len(inside) == sum(len(config_field_bytes(w, v)) - 1 for _, w, v in CONFIG_TABLE)
    for n in inside:
        with pytest.raises(p.ConfigPacketError, match="CONFIGpac"):
            p.decode_config(CONFIG_BODY[:n])


def test_the_error_names_the_field() -> None:
    with pytest.raises(p.ConfigPacketError, match=r"inside field 67 \(gyro_fw_version\)"):
        p.decode_config(CONFIG_BODY[:-1])
    with pytest.raises(p.ConfigPacketError, match=r"field 10 \(name\) .* NUL"):
        p.decode_config(CONFIG_BODY[: FIELD_ENDS[9] + 3])


def test_bytes_after_the_last_field_are_kept() -> None:
    config = p.decode_config(CONFIG_BODY + b"\x07\x08")
    assert config.extra == b"\x07\x08" and config.gyro_fw_version == -3


def test_unparseable_packet_raises_from_the_strict_parser_and_is_counted() -> None:
    broken = arcos_frame(CONFIG_BODY[:-1])
    strict = p.SipParser(strict=True)
    strict.feed(broken + CONFIG_PACKET)
    with pytest.raises(p.ConfigPacketError):
        strict.next_packet()
    assert isinstance(strict.next_packet(), p.ConfigPacket)  # the stream goes on
    assert strict.stats.malformed == 1
    assert isinstance(p.ConfigPacketError("x"), p.P3atRemoteProtocolError)


def test_encoder_refuses_a_field_after_an_unknown_one() -> None:
    with pytest.raises(p.P3atLocalProtocolError, match="trans_vel_max is set"):
        p.encode_config_packet(p.ConfigPacket(robot_type="Pioneer", trans_vel_max=700))
    with pytest.raises(p.P3atLocalProtocolError, match="does not fit"):
        p.encode_config_packet(p.ConfigPacket(**{**EXPECTED, "watchdog_ms": 70000}))  # type: ignore[arg-type]


def _driver_receiving_config() -> P3atRobot:
    robot = P3atRobot("loop://")
    robot.params = params_for_subclass("p3at")  # past the handshake: packets are dispatched
    return robot


def test_every_split_of_the_packet_through_the_drivers_receiver() -> None:
    for cut in range(len(CONFIG_PACKET) + 1):
        robot = _driver_receiving_config()
        robot._on_data(CONFIG_PACKET[:cut])
        if cut < len(CONFIG_PACKET):
            assert robot.config is None, cut
        robot._on_data(CONFIG_PACKET[cut:])
        assert robot.config == p.ConfigPacket(**EXPECTED), cut  # type: ignore[arg-type]
        assert robot.stats().dropped_bytes == 0 and robot.stats().malformed == 0


def test_the_drivers_receiver_records_an_unparseable_packet() -> None:
    robot = _driver_receiving_config()
    robot._on_data(arcos_frame(CONFIG_BODY[:-1]))
    assert robot.config is None and robot.stats().malformed == 1
    assert isinstance(robot._config_error, p.ConfigPacketError)


def test_description_names_what_the_robot_reported() -> None:
    text = describe_config(p.decode_config(CONFIG_BODY))
    for part in (
        "Pioneer/p3at serial AT0123 name PIONEER_AT firmware AROS 1.9",
        "TransVelMax 700 mm/s (top 1200)",
        "RotVelMax 120 deg/s (top 300)",
        "TransAccel 250 / TransDecel 550 mm/s^2 (top 2000)",
        "SipCycle 100 ms, Watchdog 2000 ms",
        "(67 of 67 fields)",
    ):
        assert part in text
    short = describe_config(p.decode_config(CONFIG_BODY[: FIELD_ENDS[19]]))
    assert "TransVelMax ? mm/s (top 1200)" in short and "(19 of 67 fields)" in short
