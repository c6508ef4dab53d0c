"""The e-stop's own lane from the web process to the control process: a pipe written by the request itself.

A multiprocessing queue hands each message to a feeder thread, which needs the GIL to pickle and write it:
behind a busy event loop, or any thread that holds the GIL, that wait alone was up to a switch interval
(5 ms) and more. Here the sender writes the frame into the pipe in its own call, and the control process
sleeps between ticks on the pipe's read end (wait), so an e-stop wakes it at once instead of waiting for
the next tick. Each frame is one write of at most PIPE_BUF bytes, which POSIX makes atomic: senders on
several threads need no lock, and a full pipe refuses a frame whole (Full), never half of one.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import select
import struct
from typing import Any

from app.control.shared import commands as c

_HEADER = struct.Struct("<I")
_MAX_FRAME = select.PIPE_BUF


class Full(RuntimeError):
    """The control process has not read the lane for as many e-stops as the pipe holds."""


class EStopLane:
    """Made by the web process, passed to the spawned control process (the two ends travel as
    multiprocessing connections); send() on the web's side, wait() and read() on the control process's."""

    def __init__(self) -> None:
        self._reader, self._writer = mp.Pipe(duplex=False)
        self._buffer = b""
        self._ready = False

    def __getstate__(self) -> dict[str, Any]:
        return {"_reader": self._reader, "_writer": self._writer, "_buffer": b"", "_ready": False}

    def _prepare(self) -> None:
        if not self._ready:
            os.set_blocking(self._reader.fileno(), False)
            os.set_blocking(self._writer.fileno(), False)
            self._ready = True

    def send(self, envelope: c.Envelope) -> None:
        self._prepare()
        body = pickle.dumps(envelope, protocol=pickle.HIGHEST_PROTOCOL)
        frame = _HEADER.pack(len(body)) + body
        if len(frame) > _MAX_FRAME:
            raise ValueError(f"an e-stop frame of {len(frame)} bytes is over PIPE_BUF ({_MAX_FRAME})")
        try:
            written = os.write(self._writer.fileno(), frame)
        except BlockingIOError:
            raise Full("the control process is busy: it has not taken its e-stops") from None
        except OSError:  # closed: the control process is gone and its lane released
            raise Full("the control process is gone") from None
        if written != len(frame):  # a pipe writes a frame up to PIPE_BUF whole or not at all
            raise RuntimeError(f"a short write on the e-stop lane ({written} of {len(frame)} bytes)")

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to timeout_s, or until an e-stop is in the lane (True)."""
        readable, _, _ = select.select([self._reader.fileno()], [], [], max(timeout_s, 0.0))
        return bool(readable)

    def read(self, limit: int) -> list[c.Envelope]:
        """The e-stops in the lane, at most limit (the rest stay for the next call); never blocks."""
        self._prepare()
        while True:
            try:
                chunk = os.read(self._reader.fileno(), 65536)
            except BlockingIOError:
                break
            if not chunk:
                break  # the web process's end is closed
            self._buffer += chunk
        out: list[c.Envelope] = []
        while len(out) < limit and len(self._buffer) >= _HEADER.size:
            (size,) = _HEADER.unpack_from(self._buffer)
            if len(self._buffer) < _HEADER.size + size:
                break
            out.append(pickle.loads(self._buffer[_HEADER.size : _HEADER.size + size]))
            self._buffer = self._buffer[_HEADER.size + size :]
        return out

    def empty(self) -> bool:
        return not self._buffer and not self.wait(0.0)

    def close(self) -> None:
        self._reader.close()
        self._writer.close()
