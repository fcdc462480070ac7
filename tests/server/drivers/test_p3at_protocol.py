"""The sans-I/O ARCOS codec against the golden byte vectors of the protocol notes."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.drivers.p3at import protocol as p
from tests.server.drivers.vectors import SIP_IDLE, SIP_MOVING, SYNC2_REPLY, VEL2_RAW_TWOS_COMPLEMENT


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# Notes section 3 (every host packet was accepted by AMRISim).
HOST_VECTORS = {
    "SYNC0": (p.encode_sync(0), "FA FB 03 00 00 00"),
    "PULSE": (p.encode_pulse(), "FA FB 03 00 00 00"),
    "SYNC1": (p.encode_sync(1), "FA FB 03 01 00 01"),
    "OPEN": (p.encode_open(), "FA FB 03 01 00 01"),
    "SYNC2": (p.encode_sync(2), "FA FB 03 02 00 02"),
    "CLOSE": (p.encode_close(), "FA FB 03 02 00 02"),
    "CONFIG": (p.encode_config(), "FA FB 03 12 00 12"),
    "E_STOP": (p.encode_estop(), "FA FB 03 37 00 37"),
    "ENABLE 1": (p.encode_enable(True), "FA FB 06 04 3B 01 00 05 3B"),
    "SONAR 0": (p.encode_sonar(False), "FA FB 06 1C 3B 00 00 1C 3B"),
    "VEL +300": (p.encode_vel(300), "FA FB 06 0B 3B 2C 01 37 3C"),
    "RVEL -20": (p.encode_rvel(-20), "FA FB 06 15 1B 14 00 29 1B"),
    "VEL2 200,200": (p.encode_vel2(200, 200), "FA FB 06 20 3B 0A 0A 2A 45"),
    "VEL2 100,300": (p.encode_vel2(100, 300), "FA FB 06 20 3B 0F 05 2F 40"),
    "VEL2 300,300": (p.encode_vel2(300, 300), "FA FB 06 20 3B 0F 0F 2F 4A"),
    "VEL2 -200,200": (p.encode_vel2(-200, 200), "FA FB 06 20 1B F6 09 16 24"),
}
ROBOT_VECTORS = [SYNC2_REPLY, SIP_IDLE, SIP_MOVING, h("FA FB 03 00 00 00"), h("FA FB 03 01 00 01")]


@pytest.mark.parametrize("name", sorted(HOST_VECTORS))
def test_host_packets_match_the_notes(name: str) -> None:
    encoded, expected = HOST_VECTORS[name]
    assert encoded == h(expected)


def test_checksum_working_of_the_notes() -> None:
    assert p.checksum(h("04 3B 01 00")) == 0x053B
    assert p.checksum(h("0B 3B 2C 01")) == 0x373C
    assert p.checksum(h("00")) == 0x0000
    assert p.checksum(h("37")) == 0x0037  # odd length: last byte XORed into the low byte
    assert p.checksum(h("01 02 03")) == (0x0102 ^ 0x03)


@pytest.mark.parametrize(
    "packet",
    [HOST_VECTORS["VEL2 -200,200"][0], VEL2_RAW_TWOS_COMPLEMENT],
    ids=["aria-style", "raw-twos-complement"],
)
def test_both_vel2_wire_forms_decode_to_the_same_wheels(packet: bytes) -> None:
    parser = p.CommandParser()
    parser.feed(packet)
    (command,) = parser.commands()
    assert command.command == p.Command.VEL2
    assert p.decode_vel2_word(command.int_arg) == (-10, 10)


def test_vel2_wire_order_is_right_byte_then_left_byte() -> None:
    parser = p.CommandParser()
    parser.feed(HOST_VECTORS["VEL2 100,300"][0])
    (command,) = parser.commands()
    assert p.decode_vel2_word(command.int_arg) == (5, 15)


def test_client_commands_decode_with_sign_and_strings() -> None:
    parser = p.CommandParser()
    parser.feed(p.encode_rvel(-20) + p.encode_vel(300) + p.encode_command(p.Command.SAY, "ab"))
    commands = parser.commands()
    assert [(c.command, c.arg) for c in commands] == [(21, -20), (11, 300), (15, b"ab")]
    assert commands[0].name == "RVEL"


def test_sync2_reply_decodes_name_class_subclass_and_reencodes() -> None:
    parser = p.SipParser()
    parser.feed(SYNC2_REPLY)
    reply = parser.next_packet()
    assert reply == p.SyncReply(2, "AMRISim", "Pioneer", "p3at")
    assert isinstance(reply, p.SyncReply)
    assert p.encode_sync_reply(reply) == SYNC2_REPLY


def test_idle_sip_fields() -> None:
    sip = p.decode_standard_sip(SIP_IDLE[3:-2])
    assert (sip.type, sip.xpos, sip.ypos, sip.thpos) == (0x32, 0, 0, 0)
    assert sip.battery_dv == 130 and sip.battery_x10 == 130
    assert sip.motors_enabled and not sip.estop_pressed and not sip.moving
    assert (sip.digin, sip.digout, sip.temperature, sip.state_of_charge) == (255, 255, -127, 0)
    assert sip.sonar == () and sip.extra == b""


def test_moving_sip_fields() -> None:
    sip = p.decode_standard_sip(SIP_MOVING[3:-2])
    assert sip.xpos == 870
    assert sip.xpos * 0.465 == pytest.approx(404.6, abs=0.1)
    assert (sip.left_vel, sip.right_vel) == (300, 300)


@pytest.mark.parametrize("packet", ROBOT_VECTORS)
def test_robot_vectors_reencode_byte_exact(packet: bytes) -> None:
    parser = p.SipParser()
    parser.feed(packet)
    decoded = parser.next_packet()
    if isinstance(decoded, p.StandardSip):
        assert p.encode_standard_sip(decoded) == packet
    else:
        assert isinstance(decoded, p.SyncReply)
        assert p.encode_sync_reply(decoded) == packet


@pytest.mark.parametrize("packet", ROBOT_VECTORS + [v[0] for v in HOST_VECTORS.values()])
def test_every_split_point_gives_the_packet_once(packet: bytes) -> None:
    framer_whole = p.PacketFramer()
    framer_whole.feed(packet)
    whole = framer_whole.next_raw()
    assert isinstance(whole, p.RawPacket)
    for cut in range(len(packet) + 1):
        framer = p.PacketFramer()
        framer.feed(packet[:cut])
        if cut < len(packet):
            assert framer.next_raw() is p.NEED_DATA
        framer.feed(packet[cut:])
        got = [framer.next_raw() for _ in range(2)]
        assert got[1] is p.NEED_DATA
        assert got[0] == whole
        assert framer.stats.dropped_bytes == 0


def test_concatenated_packets_fed_byte_by_byte() -> None:
    stream = b"".join(ROBOT_VECTORS) * 3
    parser = p.SipParser()
    out = []
    for byte in stream:
        parser.feed(bytes([byte]))
        out.extend(parser.packets())
    assert len(out) == 3 * len(ROBOT_VECTORS)
    assert out[1] == out[1 + len(ROBOT_VECTORS)]
    assert parser.stats.packets == len(out) and parser.stats.dropped_bytes == 0


def test_leading_garbage_and_false_headers_are_skipped() -> None:
    garbage = h("00 FA 11 FA FB 01 FA FB FF 7E")  # lone FA, FA FB with impossible counts
    parser = p.SipParser()
    parser.feed(garbage + SIP_IDLE + b"\x13\x37" + SIP_MOVING)
    packets = parser.packets()
    assert [pk.xpos for pk in packets if isinstance(pk, p.StandardSip)] == [0, 870]
    assert parser.stats.bad_counts == 2
    assert parser.stats.dropped_bytes == len(garbage) + 2


def test_corrupted_checksum_is_dropped_and_counted() -> None:
    bad = bytearray(SIP_MOVING)
    bad[-1] ^= 0x01
    parser = p.SipParser()
    parser.feed(bytes(bad) + SIP_IDLE)
    packets = parser.packets()
    assert len(packets) == 1 and isinstance(packets[0], p.StandardSip)
    assert packets[0].xpos == 0
    assert parser.stats.bad_checksums == 1


def test_corrupted_body_byte_is_dropped() -> None:
    bad = bytearray(SIP_IDLE)
    bad[10] ^= 0x40
    parser = p.SipParser()
    parser.feed(bytes(bad))
    assert parser.packets() == []
    assert parser.stats.bad_checksums == 1


def test_a_valid_packet_hidden_behind_a_truncated_one_is_found() -> None:
    # A header whose count swallows the next packet must not lose that packet.
    parser = p.SipParser()
    parser.feed(h("FA FB 30 32 00") + SIP_MOVING + b"\x00" * 60)
    packets = parser.packets()
    assert [pk.xpos for pk in packets if isinstance(pk, p.StandardSip)] == [870]


def test_sip_tail_fields_are_optional() -> None:
    body = SIP_IDLE[3:-2]
    short = p.decode_standard_sip(body[:20])
    assert short.grip_state is None and short.battery_x10 is None and short.rotvel is None
    assert short.battery_decivolts == 130
    mid = p.decode_standard_sip(body[:28])  # up to CHARGE STATE
    assert mid.battery_x10 == 130 and mid.charge_state == 0 and mid.rotvel is None
    longer = p.decode_standard_sip(body + b"\x01\x02\x03")
    assert longer.extra == b"\x01\x02\x03"
    assert p.encode_standard_sip(short) == p.frame(body[:20])
    assert p.encode_standard_sip(mid) == p.frame(body[:28])


def test_sip_microcontroller_time_and_flags3_are_read_like_aria() -> None:
    # ARIA's processMotorPacket reads uC time (u32, us) and FLAGS3 (u32) after the state of
    # charge when the SIP carries them; before, they ended up in `extra`.
    body = SIP_IDLE[3:-2] + (123_456_789).to_bytes(4, "little") + bytes.fromhex("0100 0080")
    sip = p.decode_standard_sip(body)
    assert (sip.uc_time_us, sip.flags3, sip.extra) == (123_456_789, 0x80000001, b"")
    assert p.encode_standard_sip(sip) == p.frame(body)
    no_flags3 = p.decode_standard_sip(body[:-4])
    assert (no_flags3.uc_time_us, no_flags3.flags3) == (123_456_789, None)


def test_a_sip_field_carried_in_part_ends_the_tail() -> None:
    # One byte after CHARGE STATE is half a ROTVEL: it and every later field are absent (the
    # byte must not be read as TEMPERATURE, a one-byte field further on).
    body = SIP_IDLE[3:-2][:28] + b"\x9c"
    sip = p.decode_standard_sip(body)
    assert sip.charge_state == 0 and sip.rotvel is None
    assert sip.temperature is None and sip.state_of_charge is None
    assert sip.extra == b"\x9c"


def test_stall_and_bumper_bits() -> None:
    sip = p.decode_standard_sip(SIP_IDLE[3:-2])
    from dataclasses import replace

    hit = replace(sip, stall_bumpers=0b0000_0101_0000_0011)
    assert hit.left_stall and hit.right_stall
    assert hit.bumpers == 0b1 | (0b10 << 7)


def test_sonar_readings_decode() -> None:
    sip = p.decode_standard_sip(SIP_IDLE[3:-2])
    from dataclasses import replace

    with_sonar = replace(sip, sonar=(p.SonarReading(3, 1234), p.SonarReading(12, 5000)))
    parser = p.SipParser()
    parser.feed(p.encode_standard_sip(with_sonar))
    got = parser.next_packet()
    assert isinstance(got, p.StandardSip)
    assert got.sonar == (p.SonarReading(3, 1234), p.SonarReading(12, 5000))


def test_encoder_and_config_packets_roundtrip() -> None:
    enc = p.EncoderPacket(-123456, 987654)
    parser = p.SipParser()
    config = p.ConfigPacket(
        "Pioneer", "p3at", "SIM", 1, 300, 1200, 100, 300, 400, "AMRISim",
        100, 0, 0, 0, 1, 1, 110, 16570, 2000,
    )  # fmt: skip
    parser.feed(p.encode_encoder_packet(enc) + p.encode_config_packet(config))
    assert parser.packets() == [enc, config]


def test_local_errors_for_illegal_commands() -> None:
    with pytest.raises(p.P3atLocalProtocolError):
        p.encode_vel(40000)
    with pytest.raises(p.P3atLocalProtocolError):
        p.encode_vel2(3000, 0)  # 150 units does not fit a signed byte
    with pytest.raises(p.P3atLocalProtocolError):
        p.encode_command(p.Command.SAY, "x" * 200)
    with pytest.raises(p.P3atLocalProtocolError):
        p.frame(b"\x00" * 199)
    with pytest.raises(p.P3atLocalProtocolError):
        p.encode_sync(3)
    with pytest.raises(ValueError):  # local errors are ValueErrors too
        p.encode_setv(-1)


def test_remote_errors_for_malformed_packets() -> None:
    short_sip = p.frame(h("32 00 00 00"))
    lenient = p.SipParser()
    lenient.feed(short_sip + SIP_IDLE)
    assert len(lenient.packets()) == 1 and lenient.stats.malformed == 1
    strict = p.SipParser(strict=True)
    strict.feed(short_sip)
    with pytest.raises(p.P3atRemoteProtocolError):
        strict.next_packet()
    with pytest.raises(p.P3atRemoteProtocolError):
        p.decode_client_command(h("0B 3B 01"))
    with pytest.raises(p.P3atRemoteProtocolError):
        p.decode_client_command(h("0B 99 01 00"))


def test_unknown_packet_types_are_reported_not_dropped() -> None:
    parser = p.SipParser()
    parser.feed(p.frame(h("62 01 02")))
    assert parser.packets() == [p.UnknownPacket(0x62, h("62 01 02"))]


sip_strategy = st.builds(
    p.StandardSip,
    type=st.sampled_from([0x32, 0x33]),
    xpos=st.integers(0, 0x7FFF),
    ypos=st.integers(0, 0x7FFF),
    thpos=st.integers(-2048, 4095),
    left_vel=st.integers(-2000, 2000),
    right_vel=st.integers(-2000, 2000),
    battery_dv=st.integers(0, 255),
    stall_bumpers=st.integers(0, 0xFFFF),
    control=st.integers(-2048, 2048),
    flags=st.integers(0, 0xFFFF),
    compass=st.integers(0, 255),
    sonar=st.lists(
        st.builds(p.SonarReading, st.integers(0, 15), st.integers(0, 0xFFFF)), max_size=16
    ).map(tuple),
)


@settings(max_examples=150, deadline=None)
@given(sip=sip_strategy, garbage=st.lists(st.binary(max_size=12), min_size=3, max_size=3))
def test_property_sips_survive_garbage_between_packets(
    sip: p.StandardSip, garbage: list[bytes]
) -> None:
    garbage = [g.replace(b"\xfa", b"\x00") for g in garbage]  # no accidental headers
    packet = p.encode_standard_sip(sip)
    parser = p.SipParser()
    parser.feed(garbage[0] + packet + garbage[1] + packet + garbage[2])
    assert parser.packets() == [sip, sip]
    assert parser.stats.dropped_bytes == sum(len(g) for g in garbage)


@settings(max_examples=100, deadline=None)
@given(value=st.integers(-32767, 32767), command=st.integers(0, 255))
def test_property_int_arguments_roundtrip(value: int, command: int) -> None:
    parser = p.CommandParser()
    parser.feed(p.encode_command(command, value))
    assert parser.commands() == [p.ClientCommand(command, value)]
