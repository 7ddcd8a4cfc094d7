"""Ctrl-C during a long host loop, taken at the loop's safe points.

Python raises `KeyboardInterrupt` wherever the main thread happens to be when SIGINT arrives.
During a jitted call that is inside JAX's compilation (the first step of a run compiles for a
minute or more): the exception comes out of XLA's compile call, and an interpreter that exits
after it, with XLA's compile still under way in this or another thread, dies of SIGSEGV or of
`std::terminate` ("FATAL: exception not rethrown": the exiting interpreter ends a thread that is
still inside XLA's C++ code), exit status 134 or 139 instead of 130.

Inside `DeferredInterrupt()`, SIGINT only records the request (and says once that the run stops
after the current step); the loop calls `check()` between steps, where a `KeyboardInterrupt`
is safe: the state is whole, the checkpoint can be written. A second Ctrl-C raises at once
(Python's own behaviour). Outside the main thread, where no signal handler can be set, it does
nothing and Ctrl-C keeps its default behaviour.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

NOTE = "interrupt: stopping after the current step (it may be compiling); Ctrl-C again to stop now"


class DeferredInterrupt:
    """A context manager deferring SIGINT to `check()` calls (see the module docstring)."""

    def __init__(self, note: str = NOTE):
        self.note = note
        self.requested = False
        self._previous = None
        self._installed = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:  # the second Ctrl-C: at once
            raise KeyboardInterrupt
        self.requested = True
        print(self.note, file=sys.stderr, flush=True)

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def check(self) -> None:
        """Raise `KeyboardInterrupt` if Ctrl-C was pressed since entering."""
        if self.requested:
            raise KeyboardInterrupt
