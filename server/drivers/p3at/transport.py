"""Serial transport for the P3-AT: a pyserial URL, one reader thread, writes under a lock.

`serial.serial_for_url` means `/dev/ttyUSB0`, `socket://host:port`, `loop://` and
`spy:///dev/ttyUSB0?file=wire.log` all work without code changes. The reader thread owns
`read()` and hands every chunk to `on_data`; a failing port is recorded in `error` and
reported through `on_error`, never hidden. Timestamps use `time.monotonic()`.

A `socket://` port (the simulator, AMRISim, serial-to-TCP bridges) gets `TCP_NODELAY`:
pyserial leaves Nagle's algorithm on there (its `rfc2217://` sets the option), which holds a
command back while an earlier one is unacknowledged, i.e. up to the peer's delayed ACK
(40 ms on Linux), for every command sent within that time of the previous one (a VEL after a
keep-alive); and the reader takes the socket's whole buffer at each wake-up.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import serial
from serial.urlhandler import protocol_socket

from server.drivers.errors import DriverInitError, DriverIOError

log = logging.getLogger(__name__)

#: Most bytes one read of a TCP port takes (ARCOS packets are < 256 bytes).
READ_CHUNK_BYTES = 4096


def _tcp_socket(port: Any) -> socket.socket | None:
    """The TCP socket of a pyserial `socket://` port (kept in its `_socket`), else None."""
    if not isinstance(port, protocol_socket.Serial):
        return None
    sock = getattr(port, "_socket", None)
    if isinstance(sock, socket.socket) and sock.family in (socket.AF_INET, socket.AF_INET6):
        return sock
    return None


def set_tcp_nodelay(port: Any) -> bool:
    """Turn Nagle's algorithm off on a pyserial `socket://` port (pyserial never does).

    Returns True if the option is now set, False for any other port (a device, `loop://`,
    `rfc2217://`, which sets it itself).
    """
    sock = _tcp_socket(port)
    if sock is None:
        return False
    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except OSError as error:
        log.warning("cannot set TCP_NODELAY on %r: %s", port, error)
        return False
    return True


class SerialTransport:
    """A byte pipe to the robot.

    Parameters
    ----------
    url:
        Any pyserial URL.
    on_data:
        Called from the reader thread with each chunk of received bytes.
    on_error:
        Called once from the reader thread when reading fails (the port is gone).
    baudrate:
        Initial baud rate (the P3-AT host port starts at 9600; ignored for sockets).
    read_timeout_s:
        Reader poll period (s); also bounds how long `close()` waits for the thread.
    write_timeout_s:
        A write that does not complete within this time raises `DriverIOError`.
    """

    def __init__(
        self,
        url: str,
        *,
        on_data: Callable[[bytes], None],
        on_error: Callable[[BaseException], None] | None = None,
        baudrate: int = 9600,
        read_timeout_s: float = 0.05,
        write_timeout_s: float = 1.0,
    ) -> None:
        if not url:
            raise ValueError("the robot URL is empty")
        self.url = url
        self.baudrate = baudrate
        self._on_data = on_data
        self._on_error = on_error
        self._read_timeout_s = read_timeout_s
        self._write_timeout_s = write_timeout_s
        self._port: Any = None
        self._write_lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.last_rx_s: float | None = None
        self.bytes_rx = 0
        self.bytes_tx = 0

    @property
    def is_open(self) -> bool:
        return self._port is not None and self.error is None

    @property
    def tcp_nodelay(self) -> bool | None:
        """Whether the `socket://` port has `TCP_NODELAY` set (None: not a `socket://` port)."""
        sock = _tcp_socket(self._port)
        if sock is None:
            return None
        return bool(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))

    @property
    def is_socket(self) -> bool:
        return self.url.startswith(("socket://", "rfc2217://", "loop://"))

    def open(self) -> None:
        """Open the port and start the reader thread. Raises `DriverInitError`."""
        if self._port is not None:
            return
        try:
            port = serial.serial_for_url(
                self.url,
                baudrate=self.baudrate,
                timeout=self._read_timeout_s,
                write_timeout=self._write_timeout_s,
            )
        except (serial.SerialException, OSError, ValueError) as error:
            raise DriverInitError(f"cannot open robot port {self.url!r}: {error}") from error
        set_tcp_nodelay(port)
        self._port = port
        self.error = None
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._read_loop, name=f"p3at-reader {self.url}", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Stop the reader and close the port. Safe to call twice; never raises."""
        self._stop.set()
        port, self._port = self._port, None
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=max(1.0, 4 * self._read_timeout_s))
        if port is not None:
            try:
                port.close()
            except Exception as error:  # closing a dead port must not mask the real fault
                log.warning("closing %s failed: %s", self.url, error)

    def write(self, data: bytes) -> None:
        """Write all of `data`. Raises `DriverIOError` if the port is closed or fails."""
        with self._write_lock:
            port = self._port
            if port is None:
                raise DriverIOError(f"robot port {self.url!r} is not open")
            if self.error is not None:
                raise DriverIOError(f"robot port {self.url!r} failed: {self.error}")
            try:
                port.write(data)
            except (serial.SerialException, OSError, ValueError) as error:
                raise DriverIOError(f"writing to {self.url!r} failed: {error}") from error
            self.bytes_tx += len(data)

    def flush(self) -> None:
        """Wait until written data has left (best effort; errors are ignored)."""
        with self._write_lock:
            port = self._port
            if port is None:
                return
            try:
                port.flush()
            except Exception as error:
                log.debug("flush on %s failed: %s", self.url, error)

    def set_baudrate(self, baudrate: int) -> None:
        """Change the port speed (ignored by socket/loop ports)."""
        self.baudrate = baudrate
        port = self._port
        if port is not None:
            try:
                port.baudrate = baudrate
            except (serial.SerialException, OSError, ValueError) as error:
                raise DriverIOError(f"cannot set {baudrate} baud on {self.url!r}") from error

    def reset_input(self) -> None:
        port = self._port
        if port is not None:
            try:
                port.reset_input_buffer()
            except Exception as error:
                log.debug("reset_input_buffer on %s failed: %s", self.url, error)

    def _read_chunk(self, port: Any) -> bytes:
        """Whatever the port holds now, waiting up to the read timeout for a first byte.

        pyserial's socket:// reports `in_waiting` as 0 or 1, so its `read(in_waiting)` hands
        over one byte per call (a SIP took ~45 reader wake-ups, each taking the GIL from the
        console's other threads): on a TCP port, read the socket's whole buffer at once.
        """
        sock = _tcp_socket(port)
        if sock is None:
            waiting = port.in_waiting
            return bytes(port.read(waiting if waiting > 0 else 1))
        if not select.select([sock], [], [], self._read_timeout_s)[0]:
            return b""
        try:
            data = sock.recv(READ_CHUNK_BYTES)
        except (BlockingIOError, InterruptedError):
            return b""
        if not data:
            raise serial.SerialException("socket disconnected")
        return data

    def _read_loop(self) -> None:
        port = self._port
        while not self._stop.is_set() and port is not None:
            try:
                data = self._read_chunk(port)
            except Exception as error:
                if self._stop.is_set():
                    return
                self.error = error
                log.warning("robot port %s failed: %s", self.url, error)
                if self._on_error is not None:
                    self._on_error(error)
                return
            if data:
                self.last_rx_s = time.monotonic()
                self.bytes_rx += len(data)
                try:
                    self._on_data(bytes(data))
                except Exception:  # a parser bug must not kill the reader silently
                    log.exception("robot data handler failed")
