"""The emulator's Modbus framing, request by request, without sockets."""

import struct

import pytest

from app.rig.modbus_server import MBAP, Delivery, ModbusTcpServer, RegisterBank


@pytest.fixture
def server():
    bank = RegisterBank(size=200)
    bank.words[100:104] = [11, 22, 33, 44]
    srv = ModbusTcpServer(bank, host="127.0.0.1", port=0, unit=1, clock=lambda: 0.0, decide=Delivery)
    yield srv
    srv.close()


def adu(pdu: bytes, tid: int = 7, unit: int = 1) -> bytes:
    return MBAP.pack(tid, 0, len(pdu) + 1, unit) + pdu


def test_read_holding_registers(server):
    reply = server.respond(adu(struct.pack(">BHH", 3, 100, 4)))
    assert reply == adu(struct.pack(">BB4H", 3, 8, 11, 22, 33, 44))


def test_function_23_writes_before_it_reads(server):
    request = struct.pack(">BHHHHB2H", 23, 100, 2, 100, 2, 4, 5, 6)
    reply = server.respond(adu(request, tid=300))
    assert reply == adu(struct.pack(">BB2H", 23, 4, 5, 6), tid=300)
    assert server.bank.words[100:104] == [5, 6, 33, 44]


def test_write_single_and_multiple(server):
    assert server.respond(adu(struct.pack(">BHH", 6, 5, 0xBEEF))) == adu(struct.pack(">BHH", 6, 5, 0xBEEF))
    assert server.respond(adu(struct.pack(">BHHB2H", 16, 10, 2, 4, 1, 2))) == adu(struct.pack(">BHH", 16, 10, 2))
    assert server.bank.words[5] == 0xBEEF and server.bank.words[10:12] == [1, 2]


@pytest.mark.parametrize(
    ("pdu", "code"),
    [
        (struct.pack(">BHH", 1, 0, 1), 1),  # coils: not this device's
        (struct.pack(">BHH", 3, 198, 5), 2),  # past the end
        (struct.pack(">BHH", 3, 0, 126), 3),  # more than a read may ask
        (struct.pack(">BHHB2H", 16, 0, 2, 3, 1, 2), 3),  # byte count does not match
    ],
)
def test_bad_requests_get_modbus_exceptions(server, pdu, code):
    reply = server.respond(adu(pdu))
    assert reply[MBAP.size :] == bytes([pdu[0] | 0x80, code])


def test_another_unit_gets_gateway_target_failed(server):
    reply = server.respond(adu(struct.pack(">BHH", 3, 100, 1), unit=9))
    assert reply[MBAP.size :] == bytes([0x83, 0x0B])
