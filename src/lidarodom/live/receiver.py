"""A UDP receiver thread with a bounded queue: the network side never waits for the network model.

The socket is non-blocking behind ``select`` with a short timeout, so the thread
notices :meth:`UdpReceiver.close` within ``poll_s``.  Datagrams go into a
bounded queue; when the consumer falls behind (a burst faster than real time, a
slow scan) the queue fills and new datagrams are dropped and counted
(``overflow``) instead of growing memory or delaying every later scan.  The kernel
receive buffer is enlarged (``SO_RCVBUF``) to absorb bursts while the thread is
descheduled.
"""

from __future__ import annotations

import errno
import logging
import queue
import select
import socket
import threading
import time

__all__ = ["DEFAULT_PORT", "UdpReceiver"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 2368  # Velodyne data packets
_MAX_DATAGRAM = 2048  # Velodyne payloads are 1206 (data) or 512 (position) bytes
_RCVBUF_BYTES = 8 << 20


class UdpReceiver:
    """Receives datagrams on ``host:port`` in a daemon thread; :meth:`drain` hands them over."""

    def __init__(
        self, host: str = "0.0.0.0", port: int = DEFAULT_PORT, *, queue_size: int = 20_000, poll_s: float = 0.05
    ) -> None:
        self.poll_s = float(poll_s)
        self._queue: queue.Queue[tuple[bytes, float]] = queue.Queue(maxsize=queue_size)
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"--port {port}: a UDP port is 0-65535 (Velodyne data: 2368)")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # No SO_REUSEADDR: for UDP it would let a second receiver bind the same port and
            # silently take the packets; a port in use is an error that names it.
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RCVBUF_BYTES)
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            if exc.errno == errno.EADDRINUSE:
                why = (
                    f"UDP port {port} on {host} is already in use (another `lidarodom live`?); "
                    "stop it or pick another --port"
                )
            else:
                why = f"cannot listen on {host}:{port} ({exc.strerror}); check --host and --port"
            raise _bind_error(exc.errno, why) from None
        self._sock.setblocking(False)
        self.address = self._sock.getsockname()  # (host, port): port 0 picks a free one
        self.received = 0
        self.overflow = 0  # datagrams dropped because the queue was full
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="lidarodom-udp", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.address[1])

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._sock], [], [], self.poll_s)
            except (OSError, ValueError):  # the socket was closed under us
                return
            if ready:
                self._read_available()

    def _read_available(self) -> None:
        """Everything the kernel holds now (up to a bound, so stop requests stay prompt)."""
        for _ in range(4096):
            try:
                data = self._sock.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if not self._stop.is_set():
                    log.warning("UDP receive error: %s", exc)
                return
            self.received += 1
            try:
                self._queue.put_nowait((data, time.time()))
            except queue.Full:
                self.overflow += 1

    def drain(self, timeout: float = 0.1, max_items: int = 256) -> list[tuple[bytes, float]]:
        """Up to ``max_items`` queued (payload, arrival time) pairs; waits at most ``timeout`` for the first."""
        try:
            items = [self._queue.get(timeout=timeout)]
        except queue.Empty:
            return []
        while len(items) < max_items:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                break
        return items

    @property
    def backlog(self) -> int:
        return self._queue.qsize()

    def close(self, timeout: float = 0.5) -> None:
        """Stop the thread (within ``poll_s``) and close the socket."""
        self._stop.set()
        self._thread.join(timeout)
        self._sock.close()

    def __enter__(self) -> UdpReceiver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _bind_error(code: int | None, message: str) -> OSError:
    """An OSError whose text is ``message`` alone (``OSError(errno, text)`` would print "[Errno N] text")
    and whose ``errno`` still tells the cause."""
    error = OSError(message)
    error.errno = code
    return error
