"""The shared secret of the project's protocols, read from its file."""

from __future__ import annotations

from pathlib import Path

from mission.common.errors import UsageError

__all__ = ["MIN_SECRET_CHARS", "read_secret"]

MIN_SECRET_CHARS = 16


def read_secret(path: Path | None) -> bytes | None:
    """A shared secret from its file (16 characters at least), or UsageError saying why."""
    if path is None:
        return None
    try:
        data = path.read_bytes().strip()
    except OSError as exc:
        raise UsageError(f"cannot read the secret file {path}: {exc.strerror or exc}") from None
    if len(data) < MIN_SECRET_CHARS:
        raise UsageError(
            f"the secret in {path} is too short: use at least {MIN_SECRET_CHARS} characters"
        )
    return data
