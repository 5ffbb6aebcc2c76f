"""The LEAP driver against a fake Dynamixel bus that checks Protocol 2.0 byte for byte."""

from __future__ import annotations

import dynamixel_sdk as dxl
import numpy as np
import pytest

from fakes import fake_dynamixel as fd
from videodex.deploy import leap
from videodex.deploy.interface import DriverError
from videodex.deploy.leap import LeapConfig, LeapHand

# Example packets of the Protocol 2.0 e-manual (emanual.robotis.com/docs/en/dxl/protocol2/):
# ping ID 1, its status (model 1030, firmware 0x26), write 512 to Goal Position (116) of ID 1,
# read Present Position (132, 4 bytes) of ID 1 and its status (value 166).
MANUAL_PACKETS = [
    "FF FF FD 00 01 03 00 01 19 4E",
    "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D",
    "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
    "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
    "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",
]


@pytest.mark.parametrize("hexstr", MANUAL_PACKETS)
def test_crc_and_packet_builder_match_the_manual(hexstr):
    raw = bytes.fromhex(hexstr)
    assert fd.crc16(raw[:-2]) == int.from_bytes(raw[-2:], "little")
    assert fd.crc16_bitwise(raw[:-2]) == fd.crc16(raw[:-2])
    pkt = fd.parse_packet(raw)
    assert fd.make_packet(pkt.dxl_id, pkt.instruction, pkt.params) == raw


def test_sdk_packets_are_the_manual_bytes():
    bus = fd.FakeBus(ids=(1,))
    port = fd.FakePortHandler(bus)
    assert port.openPort()
    ph = dxl.PacketHandler(2.0)
    model, result, error = ph.ping(port, 1)
    assert (result, error, model) == (dxl.COMM_SUCCESS, 0, fd.MODEL_XC330_M288)
    assert port.ser.tx_log[-1] == bytes.fromhex(MANUAL_PACKETS[0])
    result, error = ph.write4ByteTxRx(port, 1, leap.ADDR_GOAL_POSITION, 512)
    assert (result, error) == (dxl.COMM_SUCCESS, 0)
    assert port.ser.tx_log[-1] == bytes.fromhex(MANUAL_PACKETS[2])
    assert bus.motors[1].get(leap.ADDR_GOAL_POSITION) == 512


def test_byte_stuffing_round_trip_and_bad_packets_are_caught():
    payload = bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x01])
    assert fd.stuff(payload) == bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x01])
    assert fd.unstuff(fd.stuff(payload)) == payload
    pkt = fd.make_packet(3, fd.INST_WRITE, payload[1:])
    assert fd.parse_packet(pkt).params == payload[1:]
    bad = bytearray(bytes.fromhex(MANUAL_PACKETS[2]))
    bad[-1] ^= 0x01
    with pytest.raises(fd.ProtocolError, match="CRC"):
        fd.parse_packet(bytes(bad))
    with pytest.raises(fd.ProtocolError, match="header"):
        fd.parse_packet(b"\xff\xff\xfe\x00" + bytes(bad[4:]))
    with pytest.raises(fd.ProtocolError, match="length"):
        fd.parse_packet(bytes(bad[:-3]) + bytes(bad[-2:]))


def test_motor_refuses_unknown_addresses_and_eeprom_writes_with_torque_on():
    bus = fd.FakeBus(ids=(0,))
    port = fd.FakePortHandler(bus)
    port.openPort()
    ph = dxl.PacketHandler(2.0)
    assert ph.write1ByteTxRx(port, 0, 13, 1)[1] == fd.ERR_ACCESS  # not in the table
    assert ph.write2ByteTxRx(port, 0, leap.ADDR_GOAL_POSITION, 1)[1] == fd.ERR_DATA_LENGTH
    assert ph.write1ByteTxRx(port, 0, leap.ADDR_TORQUE_ENABLE, 1) == (dxl.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 0, leap.ADDR_OPERATING_MODE, 5)[1] == fd.ERR_ACCESS
    value, result, error = ph.read4ByteTxRx(port, 0, leap.ADDR_PRESENT_POSITION)
    assert (value, result, error) == (2048, dxl.COMM_SUCCESS, 0)


def _hand(**kw):
    bus = fd.FakeBus(**kw)
    return bus, LeapHand(LeapConfig(), fd.FakePortHandler(bus))


def test_connect_configures_every_motor_for_current_based_position_control():
    bus, hand = _hand()
    hand.connect()
    assert not bus.protocol_errors
    for i, m in bus.motors.items():
        assert m.get(leap.ADDR_OPERATING_MODE) == leap.MODE_CURRENT_BASED_POSITION, i
        assert m.get(leap.ADDR_CURRENT_LIMIT) == 350
        assert m.get(leap.ADDR_GOAL_CURRENT) == 350
        assert m.get(leap.ADDR_POSITION_P_GAIN) == 600
        assert m.get(leap.ADDR_POSITION_D_GAIN) == 200
        assert m.get(leap.ADDR_TORQUE_ENABLE) == 1
    # the mode was written while the torque was off (else the motor would have refused it)
    writes = [p for p in bus.packets if p.instruction == fd.INST_WRITE and p.dxl_id == 5]
    addrs = [int.from_bytes(p.params[:2], "little") for p in writes]
    assert addrs.index(leap.ADDR_TORQUE_ENABLE) < addrs.index(leap.ADDR_OPERATING_MODE)


def test_goal_positions_go_out_as_one_sync_write_in_the_leap_convention():
    bus, hand = _hand()
    hand.connect()
    q = np.linspace(-0.5, 1.5, 16)
    hand.command(q)
    pkt = bus.packets[-1]
    assert pkt.instruction == fd.INST_SYNC_WRITE and pkt.dxl_id == fd.BROADCAST
    assert int.from_bytes(pkt.params[0:2], "little") == leap.ADDR_GOAL_POSITION
    assert int.from_bytes(pkt.params[2:4], "little") == 4
    block = pkt.params[4:]
    assert len(block) == 16 * 5
    for k in range(16):
        assert block[5 * k] == k
        ticks = int.from_bytes(block[5 * k + 1 : 5 * k + 5], "little", signed=True)
        assert ticks == round((q[k] + np.pi) * 4096 / (2 * np.pi))
    reading = hand.read()
    np.testing.assert_allclose(reading.position, q, atol=2 * np.pi / 4096)
    assert leap.joint_to_ticks(np.zeros(16)).tolist() == [2048] * 16


def test_read_decodes_signed_current_and_velocity():
    _, hand = _hand(tracking=0.5)
    hand.connect()
    hand.command(np.full(16, 0.3))
    r = hand.read()
    assert np.all(r.velocity > 0) and np.all(r.current > 0)  # moving up, loaded
    hand.command(np.full(16, -0.3))
    r = hand.read()
    assert np.all(r.velocity < 0) and np.all(r.current < 0)


def test_relax_turns_torque_off_and_driver_errors_are_raised():
    bus, hand = _hand()
    hand.connect()
    hand.relax()
    assert all(m.get(leap.ADDR_TORQUE_ENABLE) == 0 for m in bus.motors.values())
    bus.silent.add(7)  # a motor stops answering
    with pytest.raises(DriverError, match="sync read"):
        hand.read()
    with pytest.raises(ValueError, match="current_limit_ma"):
        LeapConfig(current_limit_ma=5000.0)


def test_over_current_is_a_driver_error():
    _, hand = _hand()
    hand.connect()
    r = hand.read()
    hand.check(r)
    r.current[3] = 600.0
    with pytest.raises(DriverError, match=r"joint 3 .*600 mA"):
        hand.check(r)


def test_a_missing_serial_port_is_a_driver_error():
    hand = LeapHand(LeapConfig(device="/dev/ttyDOESNOTEXIST"))
    with pytest.raises(DriverError, match="cannot open port /dev/ttyDOESNOTEXIST"):
        hand.connect()


def test_a_pending_hardware_error_refuses_the_connection():
    bus, hand = _hand()
    bus.motors[9].hardware_error(0x24)  # overload + overheating: the servo cut its torque
    with pytest.raises(
        DriverError, match=r"LEAP joint 9 \(id 9\): hardware error overheating, overload \(0x24\)"
    ):
        hand.connect()
    assert all(m.get(leap.ADDR_TORQUE_ENABLE) == 0 for m in bus.motors.values())
    assert not hand.torque


def test_hardware_errors_are_read_in_the_loop():
    bus, hand = _hand()
    hand.connect()
    for _ in range(7):
        hand.check(hand.read())
    bus.motors[2].hardware_error(0x01)  # input voltage: no shutdown, the Alert bit is set
    with pytest.raises(DriverError, match=r"joint 2 \(id 2\): hardware error input voltage"):
        for _ in range(hand.cfg.hardware_error_every):
            hand.check(hand.read())
    reads = [p for p in bus.packets if p.instruction == fd.INST_SYNC_READ]
    assert any(int.from_bytes(p.params[:2], "little") == leap.ADDR_HARDWARE_ERROR for p in reads)
    with pytest.raises(DriverError, match="hardware error input voltage"):
        hand.write(2, leap.ADDR_GOAL_CURRENT, 2, 100)  # any status packet's Alert bit, decoded


def test_stop_holds_the_hand_and_close_keeps_it():
    bus, hand = _hand()
    hand.connect()
    q = np.full(16, 0.4)
    hand.command(q)
    hand.hold()
    assert all(m.get(leap.ADDR_TORQUE_ENABLE) == 1 for m in bus.motors.values())
    ticks = leap.joint_to_ticks(q).tolist()
    assert [m.get(leap.ADDR_GOAL_POSITION) for m in bus.motors.values()] == ticks
    hand.close()
    assert all(m.get(leap.ADDR_TORQUE_ENABLE) == 1 for m in bus.motors.values())
