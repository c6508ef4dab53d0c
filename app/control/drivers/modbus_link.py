"""A Modbus TCP client link with a hard deadline per exchange: pymodbus for the protocol, our own socket.

pymodbus's synchronous client is quick enough (a function-23 exchange on localhost: about 75 us against
60 us on a bare socket), but its deadline is not hard. When a reply to an earlier, timed-out request
arrives while it waits, it skips that frame and starts its receive timeout again, so a read given 2 ms
took up to 5 ms against an emulator with 5 ms of added latency and then returned a sample that was late.
A control tick cannot give a read more than it has. So this link owns the socket and one absolute
deadline per exchange, and leaves to pymodbus what it does well: its PDU classes encode the request and
decode the reply, its socket framer builds the MBAP header and skips replies whose transaction id is
not the one awaited (the late ones).
"""

from __future__ import annotations

import select
import socket
import time
from typing import NoReturn

from pymodbus.framer import FramerSocket
from pymodbus.pdu import DecodePDU, ModbusPDU

MAX_BUFFERED = 4096  # bytes without a whole frame: the peer is not speaking Modbus


class NoReply(Exception):
    """No reply within the deadline; the connection may still be good."""


class LinkLost(Exception):
    """The connection is gone (refused, reset, closed by the peer, or garbage on it)."""


class ModbusLink:
    def __init__(self, host: str, port: int, unit: int) -> None:
        self.host, self.port, self.unit = host, port, unit
        self._framer = FramerSocket(DecodePDU(is_server=False))
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._tid = 0

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self, timeout_s: float) -> None:
        self.close()
        try:
            sock = socket.create_connection((self.host, self.port), timeout=timeout_s)
        except OSError as exc:
            raise LinkLost(f"cannot connect: {exc}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)  # every wait is a select() against the exchange's deadline
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._buffer = b""

    def exchange(self, request: ModbusPDU, timeout_s: float) -> ModbusPDU:
        """Send request and return its reply, or raise NoReply at the deadline, LinkLost if the link dies."""
        deadline = time.monotonic() + timeout_s
        sock = self._sock
        if sock is None:
            raise LinkLost("not connected")
        self._tid = self._tid % 0xFFFF + 1  # 1..65535: the framer does not match on id 0
        request.transaction_id, request.dev_id = self._tid, self.unit
        try:
            sock.send(self._framer.buildFrame(request))  # a few dozen bytes: the send buffer takes them whole
        except BlockingIOError:
            raise NoReply("the send buffer is full: the device is not reading") from None
        except OSError as exc:
            self._lose(f"send: {exc}")
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise NoReply
            readable, _, _ = select.select([sock], [], [], remaining)
            if not readable:
                raise NoReply
            try:
                data = sock.recv(4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                self._lose(f"receive: {exc}")
            if not data:
                self._lose("closed by the device")
            self._buffer += data
            used, reply = self._framer.handleFrame(self._buffer, self.unit, self._tid)
            self._buffer = self._buffer[used:]
            if reply is not None:
                return reply
            if len(self._buffer) > MAX_BUFFERED:
                self._lose("no Modbus frame in what the device sends")

    def _lose(self, why: str) -> NoReturn:
        self.close()
        raise LinkLost(why)
