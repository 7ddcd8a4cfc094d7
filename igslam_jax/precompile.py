"""Compiling the programs a long loop needs later, in a thread, while the loop runs.

`Precompile(compile_fn, *args)` runs `compile_fn(*args, stop=event)` in a daemon thread
started at construction: XLA compiles outside the GIL, and the per-frame step leaves part of a
core idle, so the programs are ready (cached by `jax.jit`) by the time the loop ends.
`igslam run` compiles finish's programs this way (`slam.precompile_finish`), `igslam track`
its filler's (`filler.precompile`).

As a context manager it stops the thread on leaving (`stop`): the interpreter must not exit
while the thread is inside XLA's compiler (see `igslam_jax.commands.interrupt`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from tqdm import tqdm


class Precompile:
    """`compile_fn(*args, stop=event)` in a daemon thread; `wait()` joins it and re-raises its
    error; `stop()` sets the event (compile no further program) and joins."""

    def __init__(self, compile_fn: Callable[..., None], *args: Any):
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(compile_fn, args), daemon=True)
        self._thread.start()

    def _run(self, compile_fn: Callable[..., None], args: tuple) -> None:
        try:
            compile_fn(*args, stop=self._stop)
        except BaseException as e:  # handed to the main thread by wait()
            self._error = e

    def wait(self, progress: str | None = None) -> None:
        """Join the thread and re-raise its error; `progress` labels a tqdm bar shown while
        the compilation is still under way (None = no bar)."""
        with tqdm(
            total=1, desc=progress, disable=progress is None or not self._thread.is_alive()
        ) as bar:
            self._thread.join()
            bar.update(1)
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        """Compile no further program and wait for the one compiling to end."""
        self._stop.set()
        self._thread.join()

    def __enter__(self) -> Precompile:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
