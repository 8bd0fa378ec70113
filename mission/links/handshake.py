"""The opening every client of trackpilot's protocols makes (docs/protocol.md,
docs/robot-protocol.md): the server's hello, the protocol version checked, the HMAC
answer to its nonce when it asks for one, and its welcome."""

from __future__ import annotations

import contextlib
import json
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vehicle.clients import mac_of
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.protocol import MAX_LINE_BYTES, encode_line

__all__ = ["Greeting", "HandshakeError", "handshake"]


class HandshakeError(TrackpilotError, ValueError):
    """The peer is not what was asked for, speaks another protocol, or refused us."""

    exit_code = ExitCode.FAILED


@dataclass
class Greeting:
    """An open, authenticated connection: the socket, the peer's hello, and the lines it
    sent right after its welcome (a robot's arm state, say)."""

    sock: socket.socket
    hello: dict[str, Any]
    after: list[dict[str, Any]] = field(default_factory=list)


def _line(reader: Any) -> dict[str, Any]:
    data = json.loads(reader.readline(MAX_LINE_BYTES + 1) or b"{}")
    return data if isinstance(data, dict) else {}


def handshake(
    sock: socket.socket,
    *,
    peer: str,
    is_peer: Callable[[dict[str, Any]], bool],
    not_peer: str,
    protocol: int,
    secret: bytes | None,
    lines_after: int = 0,
) -> Greeting:
    """Greet the server on ``sock`` (``peer`` names it in messages: "the vehicle";
    ``not_peer`` is what to say when its hello is not one).

    HandshakeError when it is not a ``peer``, speaks another protocol or refuses the
    secret; ConnectionError when it refused the connection at once (a full server);
    OSError and ValueError from the wire as they come. The socket is closed on every
    error."""
    reader = sock.makefile("rb")
    try:
        hello = _line(reader)
        if hello.get("type") == "error":
            raise ConnectionError(f"{peer} refused the connection: {hello.get('reason')}")
        if not is_peer(hello):
            raise HandshakeError(not_peer)
        if hello.get("protocol") != protocol:
            raise HandshakeError(
                f"{peer} speaks protocol {hello.get('protocol')}, this trackpilot "
                f"{protocol}: update the one that is older"
            )
        auth: dict[str, Any] = {"type": "auth"}
        if hello.get("auth") == "hmac-sha256":
            if not secret:
                raise HandshakeError(f"{peer} requires a shared secret: give --secret-file")
            auth["mac"] = mac_of(secret, str(hello.get("nonce")))
        sock.sendall(encode_line(auth))
        reply = _line(reader)
        if reply.get("type") != "auth_ok":
            raise HandshakeError(
                f"{peer} refused the connection: {reply.get('reason', 'no answer')}"
            )
        return Greeting(sock, hello, [_line(reader) for _ in range(lines_after)])
    except BaseException:
        with contextlib.suppress(OSError):
            sock.close()
        raise
    finally:
        reader.close()
