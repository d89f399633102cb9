"""A TCP relay in front of the live view's Foxglove SDK server that also serves ``foxglove.websocket.v1`` clients.

foxglove-sdk 0.30 accepts the WebSocket subprotocols ``foxglove.sdk.v1`` and ``foxglove.sdk.v1.1``
only and has no option for another, while clients written for foxglove_bridge 0.x (older Foxglove
Studio, Lichtblick before it added ``foxglove.sdk.v1``, ws-protocol clients) offer only
``foxglove.websocket.v1``.  ``foxglove.sdk.v1`` is that protocol under a new name (inline schemas
in ``advertise``, the same ``serverInfo`` and binary frames); ``foxglove.sdk.v1.1`` is not (a
schema table), so an old client is always mapped to ``foxglove.sdk.v1``.

:class:`SubprotocolRelay` listens on the address the user asked for and, per connection, reads
the HTTP upgrade request (up to :data:`HEAD_LIMIT` bytes), forwards it to the SDK server on a
loopback port, and forwards the response.  A request that offers ``foxglove.websocket.v1`` and
no ``foxglove.sdk.v1*`` has that offer rewritten to ``foxglove.sdk.v1`` upstream, and the
server's ``Sec-WebSocket-Protocol: foxglove.sdk.v1`` answer rewritten back; any other request
and its response pass through byte for byte (``Sec-WebSocket-Accept`` depends on the key only,
so the rewrite leaves the handshake valid).  Then bytes are piped both ways until either side
closes.  The relay runs an asyncio loop in a thread of its own; :meth:`SubprotocolRelay.close`
ends every connection, closes the listening socket and joins the thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading

__all__ = ["HEAD_LIMIT", "LEGACY_SUBPROTOCOL", "SDK_SUBPROTOCOL", "SubprotocolRelay", "rewrite_request_head"]

log = logging.getLogger(__name__)

LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
SDK_SUBPROTOCOL = "foxglove.sdk.v1"
HEAD_LIMIT = 16 * 1024  # an HTTP request or response head larger than this ends the connection
_HEAD_END = b"\r\n\r\n"
_PROTOCOL_HEADER = b"sec-websocket-protocol"
_HEAD_TIMEOUT_S = 10.0  # for a client's request head, and for the upstream's connect and response head
_CHUNK = 256 * 1024
_UPSTREAM_BUFFER = 1024 * 1024  # a StreamReader pauses reading at twice its limit
_STOP_TIMEOUT_S = 5.0


def _offers(head: bytes) -> list[str]:
    """The subprotocols offered in a request head's ``Sec-WebSocket-Protocol`` headers, in order."""
    offers: list[str] = []
    for line in head.split(b"\r\n")[1:]:
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == _PROTOCOL_HEADER:
            offers += [t.strip() for t in value.decode("latin-1").split(",") if t.strip()]
    return offers


def _replace_protocol(head: bytes, old: str, new: str) -> bytes:
    """``head`` with the token ``old`` in its ``Sec-WebSocket-Protocol`` headers replaced by ``new``."""
    lines = head.split(b"\r\n")
    for k, line in enumerate(lines[1:], start=1):
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == _PROTOCOL_HEADER:
            tokens = [t.strip() for t in value.decode("latin-1").split(",")]
            value = ", ".join(new if t == old else t for t in tokens if t)
            lines[k] = name + b": " + value.encode("latin-1")
    return b"\r\n".join(lines)


def rewrite_request_head(head: bytes) -> tuple[bytes, bool]:
    """The request head to send upstream, and whether it was rewritten for a ``foxglove.websocket.v1`` client.

    Rewritten only when the head offers ``foxglove.websocket.v1`` and no ``foxglove.sdk.v1*``;
    otherwise returned unchanged.
    """
    offers = _offers(head)
    if LEGACY_SUBPROTOCOL not in offers or any(t.startswith(SDK_SUBPROTOCOL) for t in offers):
        return head, False
    return _replace_protocol(head, LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL), True


def _bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: any free one), bound now so a port in use fails here."""
    family, *_, address = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    dualstack = family == socket.AF_INET6 and address[0] == "::" and socket.has_dualstack_ipv6()
    sock = socket.create_server(address[:2], family=family, dualstack_ipv6=dualstack)
    sock.setblocking(False)
    return sock


class SubprotocolRelay:
    """Relays ``host:port`` to a WebSocket server on ``127.0.0.1:upstream_port``, serving old-subprotocol clients.

    The listening socket is bound in the constructor (an :class:`OSError` for a port in use);
    connections are served from :meth:`start` on, by a thread named ``lidarodom-view-relay``.
    """

    thread_name = "lidarodom-view-relay"

    def __init__(self, host: str, port: int, upstream_port: int | None = None) -> None:
        self._sock: socket.socket | None = _bind(host, int(port))
        self.port: int = self._sock.getsockname()[1]
        self.upstream_port = upstream_port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._connections: set[asyncio.Task] = set()
        self.served = 0  # connections accepted
        self.legacy_served = 0  # of them, rewritten for a foxglove.websocket.v1 client

    def start(self, upstream_port: int | None = None) -> SubprotocolRelay:
        """Serve, relaying to ``upstream_port`` (or the one given to the constructor)."""
        if upstream_port is not None:
            self.upstream_port = int(upstream_port)
        if self.upstream_port is None:
            raise ValueError("the relay needs the upstream server's port")
        if self._thread is not None or self._sock is None:
            raise RuntimeError("the relay was started already")
        self._loop = asyncio.new_event_loop()
        self._stop = asyncio.Event()
        ready, failure = threading.Event(), []
        self._thread = threading.Thread(target=self._run, args=(ready, failure), name=self.thread_name, daemon=True)
        self._thread.start()
        if not ready.wait(_STOP_TIMEOUT_S) or failure:
            self.close()
            raise OSError(f"the view relay did not start ({failure[0] if failure else 'timed out'})")
        return self

    def _run(self, ready: threading.Event, failure: list) -> None:
        loop = self._loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._serve(ready, failure))
        except BaseException as exc:  # logged; the thread must end cleanly
            failure.append(exc)
            log.warning("live view relay stopped: %s", exc)
        finally:
            ready.set()
            with contextlib.suppress(Exception):
                loop.run_until_complete(loop.shutdown_asyncgens())
            asyncio.set_event_loop(None)
            loop.close()

    async def _serve(self, ready: threading.Event, failure: list) -> None:
        sock, self._sock = self._sock, None
        try:
            server = await asyncio.start_server(self._connection, sock=sock, limit=HEAD_LIMIT)
        except BaseException as exc:
            sock.close()
            failure.append(exc)
            raise
        ready.set()
        try:
            await self._stop.wait()
        finally:
            server.close()
            for task in list(self._connections):
                task.cancel()
            if self._connections:
                await asyncio.wait(self._connections, timeout=_STOP_TIMEOUT_S)
            await server.wait_closed()

    async def _connection(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._connections.add(task)
        self.served += 1
        peer = writer.get_extra_info("peername")
        upstream: asyncio.StreamWriter | None = None
        try:
            head = await asyncio.wait_for(reader.readuntil(_HEAD_END), _HEAD_TIMEOUT_S)
            head, legacy = rewrite_request_head(head)
            if legacy:
                self.legacy_served += 1
                log.info("live view: serving %s to %s through foxglove.sdk.v1", LEGACY_SUBPROTOCOL, peer)
            try:
                up_reader, upstream = await asyncio.wait_for(
                    asyncio.open_connection("127.0.0.1", self.upstream_port, limit=_UPSTREAM_BUFFER), _HEAD_TIMEOUT_S
                )
            except (OSError, TimeoutError) as exc:
                log.warning("live view relay: cannot reach the Foxglove server (%s)", exc)
                writer.write(b"HTTP/1.1 502 Bad Gateway\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
                await writer.drain()
                return
            upstream.write(head)
            await upstream.drain()
            response = await asyncio.wait_for(self._response_head(up_reader), _HEAD_TIMEOUT_S)
            if legacy:
                response = _replace_protocol(response, SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL)
            writer.write(response)
            await writer.drain()
            pipes = [asyncio.ensure_future(_pipe(reader, upstream)), asyncio.ensure_future(_pipe(up_reader, writer))]
            try:
                await asyncio.wait(pipes, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for pipe in pipes:
                    pipe.cancel()
                await asyncio.gather(*pipes, return_exceptions=True)
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError, TimeoutError) as exc:
            log.debug("live view relay: connection from %s ended: %r", peer, exc)
        except Exception:  # one connection's trouble never stops the others
            log.exception("live view relay: connection from %s failed", peer)
        except asyncio.CancelledError:  # close(): ends normally (asyncio 3.11 logs a cancelled handler as an error)
            log.debug("live view relay: connection from %s closed by the view", peer)
        finally:
            for w in (upstream, writer):
                if w is not None:
                    await _close(w)
            self._connections.discard(task)

    @staticmethod
    async def _response_head(reader: asyncio.StreamReader) -> bytes:
        head = bytearray()
        while not head.endswith(_HEAD_END):  # the upstream reader's limit is larger than HEAD_LIMIT
            line = await reader.readuntil(b"\n")
            head += line
            if len(head) > HEAD_LIMIT:
                raise asyncio.LimitOverrunError("the upstream's response head is too large", len(head))
        return bytes(head)

    def close(self) -> None:
        """Stop serving: every connection closed, the listening socket closed, the thread joined."""
        thread, self._thread = self._thread, None
        if thread is not None:
            loop, stop = self._loop, self._stop
            with contextlib.suppress(RuntimeError):  # the loop has ended already
                loop.call_soon_threadsafe(stop.set)
            thread.join(2 * _STOP_TIMEOUT_S)
            if thread.is_alive():
                log.warning("live view relay: its thread did not stop")
        if self._sock is not None:  # never started
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SubprotocolRelay:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    while data := await reader.read(_CHUNK):
        writer.write(data)
        await writer.drain()


async def _close(writer: asyncio.StreamWriter) -> None:
    writer.close()
    try:
        await asyncio.wait_for(writer.wait_closed(), 1.0)
    except (OSError, TimeoutError, asyncio.CancelledError):
        writer.transport.abort()
