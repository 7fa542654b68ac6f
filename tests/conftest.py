"""``swarm world`` and ``swarm agent`` processes for the tests, forked from a warm interpreter.

A fresh ``python -m swarm.cli.procs`` spends about 2 CPU seconds before it does anything
(importing numpy, scipy, pymunk, zenoh and numba, compiling the project's modules, loading the
cached kernels) and 0.3 s more at its exit (numba's teardown). The real-time tests run some
thirty such processes on two cores, so the ``forked`` fixture forks them instead from a fork
server (:mod:`multiprocessing`'s ``forkserver``: an interpreter spawned afresh that imported
those modules once and opens nothing, no Zenoh session, no viewer; its only other threads are
OpenBLAS's idle workers, which fork safely). Each child is a process of its own, with its own
Zenoh session and sockets, running the commands' very ``main`` (:func:`swarm.cli.procs.main`) on
the same arguments, its stdout and stderr in a file: signals, SIGKILL and exit statuses are a
process's. What it skips, a fresh interpreter starting the command and tearing down, the test
that runs ``python -m swarm.cli.procs`` itself still goes through (tests/test_processes.py's
follower test: a world and two agents).
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
from pathlib import Path

import pytest

PRELOAD = [  # what the two commands import as they run (none of it opens anything at import)
    "swarm.cli.procs",
    "swarm.procs.world",  # numpy, pymunk, zenoh
    "swarm.procs.agent",  # the brains (agents.odometry_fusion's numba kernels)
    "swarm.sim.kernels",  # the simulator's numba kernels (imported when the world builds one)
    "scenarios",  # the shipped scenarios' package (importlib.resources)
    "scipy.spatial",  # a pattern's route (relay)
    "swarm.log.runlog",  # the world's MCAP log
    "swarm.plots.figures",  # the world's trajectory.png
    "matplotlib.backends.backend_agg",
    "swarm.log.live",  # `swarm world --live` (Foxglove's SDK)
]

# Run by the forked child (``exec`` is pickled by name, so the fork server imports nothing of the
# tests): ``swarm ARGS`` with stdout in LOG, stderr in ERRORS (LOG too by default), its exit status.
COMMAND = """
import os, sys
for fd, path in ((1, log), (2, errors)):
    opened = os.open(path, os.O_WRONLY | os.O_APPEND)
    os.dup2(opened, fd)
    os.close(opened)
from swarm.cli.procs import main
sys.exit(main(args))
"""

_server: multiprocessing.context.BaseContext | None = None


def _forkserver() -> multiprocessing.context.BaseContext:
    global _server
    if _server is None:
        _server = multiprocessing.get_context("forkserver")
        _server.set_forkserver_preload(PRELOAD)
    return _server


class Forked:
    """A forked ``swarm world|agent`` process, with the part of :class:`subprocess.Popen` the tests use."""

    def __init__(self, log: Path, args: list[str], errors: Path | None = None) -> None:
        self.args = list(args)
        for path in {Path(log), Path(errors or log)}:
            path.write_text("")  # there from the start, as a Popen's output file
        scope = {"__name__": "__swarm__", "log": str(log), "errors": str(errors or log), "args": self.args}
        self._process = _forkserver().Process(target=exec, args=(COMMAND, scope), daemon=True)
        self._process.start()
        self.pid = self._process.pid

    @property
    def returncode(self) -> int | None:
        return self._process.exitcode

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(["swarm", *self.args], timeout)
        return self._process.exitcode

    def send_signal(self, sig: int) -> None:
        if self._process.exitcode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        if self._process.exitcode is None:
            self._process.kill()


@pytest.fixture(scope="session")
def forked():
    """``forked(log, args, errors=None)``: ``swarm ARGS`` (``world ...``, ``agent ...``) forked, its
    output in ``log`` (its stderr in ``errors`` if given)."""
    return Forked
