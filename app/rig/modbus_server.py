"""A small Modbus TCP server for the emulated rig: holding registers, functions 3, 6, 16 and 23.

Written here rather than taken from pymodbus's server so that the emulator owns its timing (one thread,
select() with microsecond timeouts, no event loop rounding sleeps to milliseconds) and can hold, drop or
cut replies the way a bad link does. The driver uses pymodbus's client, so every test is also a check of
this framing against an independent implementation.

The server never blocks: poll(timeout_s) waits for sockets at most that long, handles what arrived and
sends the replies that are due.
"""

from __future__ import annotations

import heapq
import itertools
import select
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

MBAP = struct.Struct(">HHHB")  # transaction id, protocol id (0), length of what follows, unit id
MAX_ADU = 260
MAX_READ = 125  # registers per read (spec)
MAX_WRITE = 123  # registers per write (spec)
MAX_RW_WRITE = 121  # registers written by function 23 (spec)
MAX_CLIENTS = 4  # connections served at once; one more is closed at once, as by a device's full connection table

ILLEGAL_FUNCTION = 1
ILLEGAL_ADDRESS = 2
ILLEGAL_VALUE = 3
GATEWAY_TARGET_FAILED = 0x0B

# what the device does with a request once it is taken off the wire
Decide = Callable[[], "Delivery"]


@dataclass(frozen=True)
class Delivery:
    delay_s: float = 0.0  # hold the request this long before serving it (link latency)
    drop: bool = False  # serve it (writes take effect) but never reply


@dataclass(frozen=True)
class Block:
    """A run of registers a client may reach: read, and written too if writable."""

    start: int
    count: int
    writable: bool

    def holds(self, address: int, count: int) -> bool:
        return self.start <= address and address + count <= self.start + self.count


class RegisterBank:
    """The device's holding registers; on_write lets the device see a write as it lands.

    With blocks given, a request must lie inside one block (and a write inside a writable one): anything
    else is answered with exception 2, illegal data address, as a PLC answers for registers it does not
    map. Without blocks the whole bank is open (the framing tests)."""

    def __init__(self, size: int = 0x10000, blocks: list[Block] | None = None) -> None:
        self.words = [0] * size
        self.blocks = blocks
        self.on_write: Callable[[int, list[int]], None] = lambda address, values: None

    def _reachable(self, address: int, count: int, write: bool) -> bool:
        if address + count > len(self.words):
            return False
        if self.blocks is None:
            return True
        return any(b.holds(address, count) and (b.writable or not write) for b in self.blocks)

    def read(self, address: int, count: int) -> list[int] | None:
        if not self._reachable(address, count, write=False):
            return None
        return self.words[address : address + count]

    def write(self, address: int, values: list[int]) -> bool:
        if not self._reachable(address, len(values), write=True):
            return False
        self.on_write(address, values)
        self.words[address : address + len(values)] = values
        return True


@dataclass
class _Client:
    sock: socket.socket
    inbox: bytearray = field(default_factory=bytearray)
    last_due: float = 0.0  # TCP keeps order: a later request is never served before an earlier one


class ModbusTcpServer:
    def __init__(
        self,
        bank: RegisterBank,
        *,
        host: str,
        port: int,
        unit: int,
        clock: Callable[[], float],
        decide: Decide,
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        self.bank = bank
        self.unit = unit
        self.max_clients = max_clients
        self.clock = clock
        self.decide = decide
        self.listener = socket.create_server((host, port), reuse_port=False)
        self.listener.setblocking(False)
        self.address = self.listener.getsockname()[:2]
        self.clients: dict[int, _Client] = {}
        self._queue: list[tuple[float, int, int, bytes, bool]] = []  # (due, order, fd, request, answer)
        self._order = itertools.count()
        self.refuse_until = 0.0  # while clock() < this, connections are accepted and closed (link down)
        self.requests = 0
        self.dropped = 0
        self.refused = 0  # connections closed at once: the link was down, or max_clients were connected

    # -- the loop's side --------------------------------------------------------------------------
    def next_due(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def poll(self, timeout_s: float) -> None:
        socks = [self.listener, *(c.sock for c in self.clients.values())]
        readable, _, _ = select.select(socks, [], [], max(timeout_s, 0.0))
        for sock in readable:
            if sock is self.listener:
                self._accept()
            else:
                self._receive(sock.fileno())
        self._serve_due()

    def disconnect_all(self, refuse_s: float = 0.0) -> None:
        for fd in list(self.clients):
            self._close(fd)
        self.refuse_until = self.clock() + refuse_s

    def close(self) -> None:
        self.disconnect_all()
        self.listener.close()

    # -- sockets ----------------------------------------------------------------------------------
    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except BlockingIOError:
            return
        if self.clock() < self.refuse_until or len(self.clients) >= self.max_clients:
            sock.close()
            self.refused += 1
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.clients[sock.fileno()] = _Client(sock)

    def _close(self, fd: int) -> None:
        client = self.clients.pop(fd, None)
        if client is not None:
            client.sock.close()
        self._queue = [item for item in self._queue if item[2] != fd]
        heapq.heapify(self._queue)

    def _receive(self, fd: int) -> None:
        client = self.clients[fd]
        try:
            data = client.sock.recv(4096)
        except (ConnectionError, BlockingIOError, OSError):
            data = b""
        if not data:
            self._close(fd)
            return
        client.inbox += data
        while len(client.inbox) >= MBAP.size:
            _, protocol, length, _ = MBAP.unpack_from(client.inbox)
            if protocol != 0 or not 2 <= length <= MAX_ADU - 6:
                self._close(fd)  # not Modbus: a device drops such a connection
                return
            if len(client.inbox) < 6 + length:
                break
            adu = bytes(client.inbox[: 6 + length])
            del client.inbox[: 6 + length]
            self.requests += 1
            delivery = self.decide()
            now = self.clock()
            due = max(now + delivery.delay_s, client.last_due)
            client.last_due = due
            if delivery.drop:
                self.dropped += 1
            heapq.heappush(self._queue, (due, next(self._order), fd, adu, not delivery.drop))

    def _serve_due(self) -> None:
        now = self.clock()
        while self._queue and self._queue[0][0] <= now:
            _, _, fd, adu, answer = heapq.heappop(self._queue)
            if fd not in self.clients:
                continue
            reply = self.respond(adu)  # a dropped reply's writes still land, as on a lossy link
            if not answer:
                continue
            try:
                self.clients[fd].sock.sendall(reply)
            except OSError:
                self._close(fd)

    # -- protocol ---------------------------------------------------------------------------------
    def respond(self, adu: bytes) -> bytes:
        """The reply ADU to a request ADU."""
        tid, _, _, unit = MBAP.unpack_from(adu)
        pdu = adu[MBAP.size :]
        body = self._execute(pdu) if unit == self.unit else _exception(pdu[0], GATEWAY_TARGET_FAILED)
        return MBAP.pack(tid, 0, len(body) + 1, unit) + body

    def _execute(self, pdu: bytes) -> bytes:
        function = pdu[0]
        try:
            if function == 3:
                address, count = struct.unpack_from(">HH", pdu, 1)
                return self._read_reply(function, address, count)
            if function == 6:
                address, value = struct.unpack_from(">HH", pdu, 1)
                if not self.bank.write(address, [value]):
                    return _exception(function, ILLEGAL_ADDRESS)
                return pdu[:5]
            if function == 16:
                address, count, nbytes = struct.unpack_from(">HHB", pdu, 1)
                if not 1 <= count <= MAX_WRITE or nbytes != 2 * count or len(pdu) < 6 + nbytes:
                    return _exception(function, ILLEGAL_VALUE)
                if not self.bank.write(address, list(struct.unpack_from(f">{count}H", pdu, 6))):
                    return _exception(function, ILLEGAL_ADDRESS)
                return pdu[:5]
            if function == 23:
                r_address, r_count, w_address, w_count, nbytes = struct.unpack_from(">HHHHB", pdu, 1)
                if not (1 <= r_count <= MAX_READ and 1 <= w_count <= MAX_RW_WRITE and nbytes == 2 * w_count):
                    return _exception(function, ILLEGAL_VALUE)
                if len(pdu) < 10 + nbytes:
                    return _exception(function, ILLEGAL_VALUE)
                # the spec: the write is performed before the read
                if not self.bank.write(w_address, list(struct.unpack_from(f">{w_count}H", pdu, 10))):
                    return _exception(function, ILLEGAL_ADDRESS)
                return self._read_reply(function, r_address, r_count)
        except struct.error:
            return _exception(function, ILLEGAL_VALUE)
        return _exception(function, ILLEGAL_FUNCTION)

    def _read_reply(self, function: int, address: int, count: int) -> bytes:
        if not 1 <= count <= MAX_READ:
            return _exception(function, ILLEGAL_VALUE)
        words = self.bank.read(address, count)
        if words is None:
            return _exception(function, ILLEGAL_ADDRESS)
        return struct.pack(f">BB{count}H", function, 2 * count, *words)


def _exception(function: int, code: int) -> bytes:
    return bytes([(function | 0x80) & 0xFF, code])
