"""One-line notices a command prints on stderr while a user would otherwise wait in silence."""

from __future__ import annotations

import contextlib
import sys
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from numba.core.event import Listener

COMPILING = (
    "compiling the simulator's kernels (once after an install or an edit, some 20 s on two cores; "
    "later runs load them in about a second)"
)
"""What :func:`say_when_compiling` says."""

_listening = False  # a process says it once


def say_when_compiling() -> None:
    """Say :data:`COMPILING` on stderr, once a process, when numba first has to compile a kernel.

    On a fresh install every kernel set compiles before a run's first step, some 20 s with
    nothing on the screen, which looks like a hang; a kernel found in numba's cache is loaded
    without compiling and says nothing. Call it before building the run (it imports numba,
    which the run imports anyway: not when the command's parser is built).
    """
    global _listening
    if _listening:
        return
    from numba.core import event

    event.register("numba:compile", compile_notice())
    _listening = True


def compile_notice(stream: TextIO | None = None) -> Listener:
    """A numba event listener that writes :data:`COMPILING` on ``stream`` (``sys.stderr`` as it is
    then, if ``None``) at the first compile it hears. A stream that cannot be written to is passed
    over: a notice must never stop a compile."""
    from numba.core import event

    class _Once(event.Listener):
        said = False

        def on_start(self, _: event.Event) -> None:
            if not self.said:
                self.said = True
                with contextlib.suppress(OSError, ValueError):  # closed, or gone with its terminal
                    print(COMPILING, file=stream or sys.stderr, flush=True)

        def on_end(self, _: event.Event) -> None:
            pass

    return _Once()
