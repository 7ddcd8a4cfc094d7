"""Atomic file writes, the one way every output of a run reaches the disk.

A file is written to a temporary file in the same folder, flushed to the disk, then renamed over
the target (`os.replace`), so a killed run leaves the old file or the new one, never half of
one. The temporary file is created with mode 0666 less the process umask, the mode any other
file the user writes gets (0644 with the usual umask 022), so all outputs share one mode. A
write the system refuses (a read-only folder, a full disk) is a `UserError` naming the file;
the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from igslam_jax.errors import UserError

_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0)


def temporary_name(path: Path) -> Path:
    """The hidden temporary file beside `path` that this process writes `path` through."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def os_reason(error: OSError) -> str:
    """The system's words for an OSError ('Permission denied'), without the repeated path."""
    return error.strerror or str(error)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (see the module docstring).

    Raises:
        UserError: naming `path`, when the system refuses the write.
    """
    path = Path(path)
    tmp = temporary_name(path)
    try:
        fd = os.open(tmp, _FLAGS, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise UserError(f"{path}: cannot write ({os_reason(e)})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    write_bytes_atomic(path, text.encode())
