"""The scenario ground station decodes on arrival only the record's kinds and the inbox's, and
the rest when a step reads it: what the steps and the record see is what decoding every
datagram gives (real UDP on loopback, messages packed by pymavlink as the vehicle packs them)."""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink

from scenarios.ground import GroundStation, frame_header


def _vehicle_messages(mav: mavlink.MAVLink) -> list[bytes]:
    """Datagrams as a vehicle sends them: one frame each, some kinds several times."""
    out = [
        mav.heartbeat_encode(2, 12, 129, 67371008, 4).pack(mav),  # armed, MISSION
        mav.highres_imu_encode(1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0, 0, 0, 1013, 0, 0, 15, 0).pack(mav),
        mav.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav),
        mav.attitude_encode(20, 0.4, 0.5, 0.6, 0, 0, 0).pack(mav),  # the live view keeps this one
        mav.command_ack_encode(400, 0).pack(mav),
        mav.statustext_encode(4, b"x" * 50, 7, 0).pack(mav),  # a chunked text: 50 bytes, then the rest
        mav.statustext_encode(4, b"yz", 7, 1).pack(mav),
        mav.mission_current_encode(3, 5, mavlink.MISSION_STATE_COMPLETE).pack(mav),
        mav.global_position_int_encode(30, 473977418, 85455939, 500000, 10000, 0, 0, 0, 0).pack(mav),
        b"\x00 not mavlink",
    ]
    hud = mav.vfr_hud_encode(1.0, 2.0, 90, 50, 10.0, 0.5).pack(mav)
    two = hud + mav.heartbeat_encode(2, 12, 1, 84148224, 4).pack(mav)  # disarmed, RTL
    return [*out, two]  # two frames in one datagram: pymavlink parses it, both count


def _fields(m) -> tuple:
    return (m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m.to_dict())


def _send(datagrams: list[bytes], gcs: GroundStation, t_us: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for d in datagrams:
            tx.sendto(d, ("127.0.0.1", gcs.port))
    gcs.receive(t_us)  # loopback datagrams are queued when sendto returns


def test_what_the_steps_and_the_record_see_is_what_decoding_everything_gives():
    vehicle, other = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None, 1, 2)
    datagrams = [*_vehicle_messages(vehicle), other.attitude_encode(99, 9, 9, 9, 0, 0, 0).pack(other)]
    reference = mavlink.MAVLink(None)  # decode every datagram, as the ground station used to
    reference.robust_parsing = True
    latest, order = {}, []
    for d in datagrams:
        reference.buf, reference.buf_index = bytearray(), 0
        reference.expected_length = mavlink.HEADER_LEN_V1 + 2
        for m in reference.parse_buffer(d) or []:
            if m.get_type() != "BAD_DATA" and m.get_srcComponent() == 1:
                latest[m.get_type()] = m
                order.append(m.get_type())
    gcs = GroundStation()
    try:
        _send(datagrams, gcs, 2_500_000)
        assert frame_header(datagrams[2]) == (mavlink.MAVLINK_MSG_ID_ATTITUDE, 1)
        assert frame_header(datagrams[-2]) is None and frame_header(b"\x00 not mavlink") is None
        assert sorted(gcs.last) == sorted(latest) and len(gcs.last) == len(latest)
        for kind, m in latest.items():
            assert _fields(gcs.last[kind]) == _fields(m), kind
        assert gcs.last["ATTITUDE"].time_boot_ms == 20 and "SYS_STATUS" not in gcs.last
        assert gcs.last.get("SYS_STATUS") is None
        assert [m.get_type() for m in gcs.inbox] == ["COMMAND_ACK"]  # what steps wait for, no telemetry
        assert gcs.modes == ["MISSION", "RTL"] and gcs.mode_changes == [(2.5, "MISSION"), (2.5, "RTL")]
        assert gcs.statustexts == [(2.5, "x" * 50 + "yz")] and gcs.mission_complete_t == 2.5
        assert gcs.mission_complete_live and gcs.armed() is False and gcs.t_s == 2.5
        assert gcs.rel_alt_m() == 10.0 and gcs.vehicle is not None

        gcs.inbox.clear()
        gcs.watch({"ATTITUDE"})  # wait_message: every one of its kind from now on
        gcs.cut = True  # the link cut: the live view freezes, the record goes on
        _send([vehicle.attitude_encode(30, 1, 1, 1, 0, 0, 0).pack(vehicle)], gcs, 3_000_000)
        assert gcs.inbox == [] and gcs.last["ATTITUDE"].time_boot_ms == 20
        _send([vehicle.statustext_encode(6, b"while cut", 0, 0).pack(vehicle)], gcs, 3_000_000)
        assert gcs.statustexts[-1] == (3.0, "while cut")
        gcs.cut = False
        _send([vehicle.attitude_encode(40, 1, 1, 1, 0, 0, 0).pack(vehicle)], gcs, 3_500_000)
        assert [(m.get_type(), m.time_boot_ms) for m in gcs.inbox] == [("ATTITUDE", 40)]
        assert gcs.last["ATTITUDE"].time_boot_ms == 40
    finally:
        gcs.sock.close()
