"""One network client of the vehicle server: its writer, its reader, and the accept loop.

Each client has a writer thread of its own, fed from a bounded queue, so that a client
that does not read is dropped instead of holding up the others; its reader enforces
the deadlines and the message rate (docs/protocol.md: under load and faults).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import hmac
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from vehicle.protocol import MAX_LINE_BYTES, encode_line

__all__ = ["Client", "Limits", "accept_loop", "mac_matches", "mac_of", "make_room", "read_lines"]

LOG = logging.getLogger("trackpilot.server")
ACCEPT_RETRY_S = 0.5  # after the accept failed for lack of resources (too many open files)
LAGGING_MESSAGES = 16  # queued for a client: about a second behind, it may be evicted


def mac_of(secret: bytes, nonce: str) -> str:
    """A client's proof that it holds the secret: HMAC-SHA256 over the server's nonce."""
    return hmac.new(secret, nonce.encode(), hashlib.sha256).hexdigest()


def mac_matches(secret: bytes, nonce: str, mac: object) -> bool:
    """Whether ``mac`` is the secret's over ``nonce`` (in constant time; compare_digest
    takes ASCII strings only)."""
    return (
        isinstance(mac, str) and mac.isascii() and hmac.compare_digest(mac, mac_of(secret, nonce))
    )


def socket_lines(
    sock: socket.socket, stop: threading.Event, end: bytes = b"\n", chunk: int = 65536
) -> Iterator[bytes]:
    """The lines a connection sends (without ``end``), until ``stop``, its close or an
    error; the socket's timeout is only how often ``stop`` is looked at."""
    buffer = b""
    while not stop.is_set():
        try:
            data = sock.recv(chunk)
        except TimeoutError:
            continue
        except OSError:
            return
        if not data:
            return
        buffer += data
        while end in buffer:
            line, buffer = buffer.split(end, 1)
            yield line


@dataclass(frozen=True)
class Limits:
    """What a client must keep to (ServerConfig's values)."""

    auth_deadline_s: float
    line_deadline_s: float
    max_messages_per_s: float


@dataclass
class Client:
    sock: socket.socket
    address: str
    nonce: str
    send_timeout_s: float = 1.0
    authenticated: bool = False
    last_seq: int = -1
    last_heartbeat: float = field(default_factory=time.monotonic)
    connected: float = field(default_factory=time.monotonic)
    alive: bool = True
    telemetry: bool = False  # subscribed to the per-step telemetry
    name: str = ""  # who holds control through this connection, as it said
    bad_messages: int = 0
    dropped: bool = False  # for not reading what it was sent
    reading: bool = False  # a reader thread owns ``sock``
    out: socket.socket | None = None  # the writer's duplicate of ``sock``
    outbox: queue.Queue[bytes | None] = field(default_factory=lambda: queue.Queue(256))

    @property
    def holder(self) -> str:
        return f"{self.name or 'a client'} ({self.address})"

    def send(self, message: dict[str, Any]) -> None:
        """Queue ``message`` for the writer; a client whose queue is full does not read
        what it is sent, and is dropped rather than let it hold up anyone."""
        if not self.alive:
            return
        try:
            self.outbox.put_nowait(encode_line(message))
        except queue.Full:
            LOG.warning("dropped %s: it does not read what the vehicle sends", self.address)
            self.dropped = True
            self.close()

    def close(self) -> None:
        """End the connection once what is queued has gone out (or could not)."""
        self.alive = False
        with contextlib.suppress(queue.Full):
            self.outbox.put_nowait(None)
        # A full queue: the writer may be stuck in a send; shutting down frees it.
        if self.outbox.full():
            with contextlib.suppress(OSError):
                self.sock.shutdown(socket.SHUT_RDWR)

    def write_loop(self) -> None:
        # A socket of its own (the same connection): its send timeout is not the
        # reader's receive timeout.
        out = self.out if self.out is not None else self.sock
        out.settimeout(self.send_timeout_s)
        try:
            while True:
                data = self.outbox.get()
                if data is None:
                    break
                out.sendall(data)
        except OSError:
            pass  # gone, or too slow to take one message within the send timeout
        finally:
            self.alive = False
            with contextlib.suppress(OSError):
                out.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                out.close()
            if not self.reading:  # nobody else holds the connection
                with contextlib.suppress(OSError):
                    self.sock.close()


def make_room(clients: list[Client], holder: Client | None) -> Client | None:
    """Which connection of a full server gives its place to a new one, or None: the
    oldest that has not authenticated (a flood of idle connections cannot keep an
    operator's e-stop out), else the one furthest behind in reading (never the holder)."""
    pending = [c for c in clients if not c.authenticated]
    if pending:
        return min(pending, key=lambda c: c.connected)
    lagging = [c for c in clients if c is not holder and c.outbox.qsize() >= LAGGING_MESSAGES]
    return max(lagging, key=lambda c: c.outbox.qsize()) if lagging else None


def accept_loop(
    listener: socket.socket, stop: threading.Event, admit: Callable[[socket.socket, str], None]
) -> None:
    """Accept connections until ``stop``; running out of descriptors is logged and
    retried, never the end of the loop."""
    listener.settimeout(0.2)
    starved = False
    while not stop.is_set():
        try:
            sock, addr = listener.accept()
        except TimeoutError:
            continue
        except OSError as exc:
            if stop.is_set():
                return
            # Out of file descriptors or buffers: wait for some to be freed (the
            # deadlines close idle connections) and go on accepting.
            if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                if not starved:
                    LOG.error("cannot accept connections: %s; retrying", exc.strerror)
                starved = True
                time.sleep(ACCEPT_RETRY_S)
                continue
            LOG.error("the listening socket failed: %s", exc)
            return
        if starved:
            LOG.warning("accepting connections again")
            starved = False
        try:
            admit(sock, f"{addr[0]}:{addr[1]}")
        except OSError as exc:  # no descriptor for the writer, or no thread
            LOG.error("cannot serve a connection from %s: %s", addr[0], exc)
            with contextlib.suppress(OSError):
                sock.close()


def read_lines(
    client: Client,
    limits: Limits,
    stop: threading.Event,
    handle: Callable[[Client, bytes], bool],
) -> None:
    """Read ``client``'s lines and ``handle`` each (False: close) until it goes, keeping
    the deadlines and the rate; the connection is closed on return."""
    buffer = b""
    line_started = 0.0
    rate = limits.max_messages_per_s
    budget = rate  # a token bucket of one second
    last = time.monotonic()
    client.sock.settimeout(0.25)
    try:
        while client.alive and not stop.is_set():
            now = time.monotonic()
            why = _overdue(client, limits, bool(buffer), line_started, now)
            if why is not None:
                client.send({"type": "error", "reason": why})
                return
            try:
                chunk = client.sock.recv(4096)
            except TimeoutError:
                continue
            if not chunk:
                break
            if not buffer:
                line_started = now
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                line_started = now
                budget = min(rate, budget + (now - last) * rate) - 1.0
                last = now
                if budget < 0.0:
                    client.send(
                        {"type": "error", "reason": f"more than {rate:g} messages a second: closed"}
                    )
                    return
                if len(line) > MAX_LINE_BYTES:
                    client.send({"type": "error", "reason": "message too long"})
                    return
                if not handle(client, line):
                    return
            if len(buffer) > MAX_LINE_BYTES:
                client.send(
                    {
                        "type": "error",
                        "reason": f"message longer than {MAX_LINE_BYTES} bytes: refused",
                    }
                )
                return
    except OSError:
        pass
    finally:
        client.close()
        with contextlib.suppress(OSError):
            client.sock.close()


def _overdue(
    client: Client, limits: Limits, partial: bool, line_started: float, now: float
) -> str | None:
    """Why the connection is closed for being too slow, or None."""
    if not client.authenticated and now - client.connected > limits.auth_deadline_s:
        return f"not authenticated within {limits.auth_deadline_s:g} s: closed"
    if partial and now - line_started > limits.line_deadline_s:
        return f"a message did not end within {limits.line_deadline_s:g} s: closed"
    return None
