"""Line-oriented text tables: the lines that hold data, and numeric fields with located errors."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

import numpy as onp

from igslam_jax.errors import UserError, where


def content_lines(lines: Iterable[str]) -> Iterator[tuple[int, str]]:
    """(1-based line number, stripped text) of each line that is not blank or a `#` comment."""
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield lineno, s


def parse_floats(
    path: str | os.PathLike, lineno: int, fields: list[str], what: str, *, finite: bool = True
) -> list[float]:
    """The fields of line `lineno` as floats; a UserError at `path:lineno` naming a
    non-numeric (or, with `finite`, a non-finite) value in the `what` line."""
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise UserError(f"{where(path, lineno)}: non-numeric value in {what} line") from None
    if finite and not onp.all(onp.isfinite(values)):
        raise UserError(f"{where(path, lineno)}: non-finite value in {what} line")
    return values
