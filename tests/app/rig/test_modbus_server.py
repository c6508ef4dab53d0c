"""The emulator's Modbus framing, request by request, without sockets."""

import socket
import struct

import pytest

from app.rig.modbus_server import MAX_CLIENTS, MBAP, Block, Delivery, ModbusTcpServer, RegisterBank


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


def test_addresses_outside_the_mapped_blocks_answer_illegal_data_address():
    bank = RegisterBank(size=200, blocks=[Block(0, 3, True), Block(100, 9, False)])
    srv = ModbusTcpServer(bank, host="127.0.0.1", port=0, unit=1, clock=lambda: 0.0, decide=Delivery)
    try:
        assert srv.respond(adu(struct.pack(">BHH", 3, 100, 9)))[MBAP.size] == 3  # the status block: a reply
        for pdu in (
            struct.pack(">BHH", 3, 3, 1),  # between the blocks
            struct.pack(">BHH", 3, 100, 10),  # one past the status block
            struct.pack(">BHH", 6, 100, 1),  # the status block is the device's: not written
            struct.pack(">BHHB2H", 16, 2, 2, 4, 1, 2),  # a write running off the command block
            struct.pack(">BHHHHB3H", 23, 50, 9, 0, 3, 6, 0, 1, 0),  # function 23 reading unmapped registers
        ):
            assert srv.respond(adu(pdu))[MBAP.size :] == bytes([pdu[0] | 0x80, 2]), pdu
    finally:
        srv.close()


def test_connections_beyond_the_devices_limit_are_closed_at_once():
    bank = RegisterBank(size=200)
    srv = ModbusTcpServer(bank, host="127.0.0.1", port=0, unit=1, clock=lambda: 0.0, decide=Delivery)
    socks = []
    try:
        for _ in range(MAX_CLIENTS + 1):
            socks.append(socket.create_connection(srv.address, timeout=5))
            srv.poll(0.5)
        assert len(srv.clients) == MAX_CLIENTS and srv.refused == 1
        last = socks[-1]
        last.settimeout(5)
        assert last.recv(10) == b""  # closed by the device
        socks[0].sendall(adu(struct.pack(">BHH", 3, 100, 4)))  # the ones taken are served
        srv.poll(0.5)
        socks[0].settimeout(5)
        assert socks[0].recv(100)[MBAP.size] == 3
    finally:
        for sock in socks:
            sock.close()
        srv.close()
