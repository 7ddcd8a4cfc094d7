"""User-facing errors and warnings.

Anything the user can cause (a missing file, a malformed line, a wrong image size, a bad config
key, NaN depth in an input) raises `UserError` with one line naming the file/line or key. The CLI
prints that line and exits with code 2, without a traceback. Input that is usable but suspect
(duplicate timestamps, say) is reported with `warn`: one line on stderr, and the command goes on.
"""

from __future__ import annotations

import sys


class UserError(Exception):
    """An error caused by user input; its message is one line naming the file, line or key."""

    exit_code = 2


def where(path: object, line: int | None = None) -> str:
    """Format a location prefix ``path:line`` for error messages (line is 1-based)."""
    return f"{path}:{line}" if line is not None else f"{path}"


def brief(error: BaseException, limit: int = 160) -> str:
    """A library's exception in a few words for a one-line message: its type and the first
    line of its text, at most `limit` characters."""
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip()]
    text = f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def warn(message: str) -> None:
    """Print ``warning: <message>`` (one line naming the file or key) to stderr."""
    print(f"warning: {message}", file=sys.stderr, flush=True)
