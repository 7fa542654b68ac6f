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
follower test: a world and an agent), and ``python -m swarm.cli.main`` tests/test_cli.py's
console-script test. ``swarm run`` interrupted by Ctrl-C or SIGTERM is forked the same way.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib
import importlib.util
import multiprocessing
import os
import subprocess
import tempfile
from pathlib import Path

import pytest

PRELOAD = [  # what the two commands import as they run (none of it opens anything at import)
    "swarm.cli.procs",
    "swarm.cli.main",  # `swarm run` (its Ctrl-C and SIGTERM tests, tests/test_run.py and test_cli.py)
    "swarm.procs.world",  # numpy, pymunk, zenoh; swarm.run.runner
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
# tests): ``swarm ARGS`` with stdout in LOG, stderr in ERRORS (LOG too by default), its exit status;
# ENTRY's ``main`` (swarm.cli.procs's for ``world`` and ``agent``, swarm.cli.main's for the others),
# with the modules named in HIDE made unimportable first (an install without an extra's package).
COMMAND = """
import importlib, os, sys
for fd, path in ((1, log), (2, errors)):
    opened = os.open(path, os.O_WRONLY | os.O_APPEND)
    os.dup2(opened, fd)
    os.close(opened)
for name in hide:
    sys.modules[name] = None
sys.exit(importlib.import_module(entry).main(args))
"""

KERNELS = (
    "swarm.sim.sight_kernels",
    "swarm.sim.kernels",
    "agents.fusion_kernels",
    "agents.pursuit_kernels",
    "agents.stream_kernels",
    "agents.sighting_kernels",
    "swarm.env.kernels",
)
"""The numba modules: each compiles its kernels when first imported after a fresh clone or an edit
(about 5, 5, 3–5, 0.5, 0.5–1, 3–4 and 1–2 s of CPU on this machine, two compiling at once), then loads
them from numba's cache beside it (under a second). Each worker takes them in its own turn of this
order (:func:`pytest_configure`), passing over one that another worker is compiling and coming
back to it: two workers split the compiling (about 13 s of a fresh clone's run, 2026-12-18), each
loading from the cache what the other compiled."""


@contextlib.contextmanager
def _compiling(module: str, wait: bool):
    """Hold a lock of ``module``'s own (a file in the temporary directory, per source file) while
    importing it; yield whether this process holds it. Another process importing it meanwhile
    waits (``wait``), then loads what this one cached, or passes it over for now."""
    origin = importlib.util.find_spec(module).origin
    digest = hashlib.sha256(origin.encode()).hexdigest()[:16]
    with open(Path(tempfile.gettempdir()) / f"swarm-numba-{digest}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another worker compiles it now
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def pytest_configure(config: pytest.Config) -> None:
    """In each pytest-xdist worker, before it collects (which imports every numba module, through
    the doctests if nothing else): import them in turns. Without it, every worker of a fresh clone
    compiles every set of kernels at once; with it, each worker goes on with the next (in its turn
    of :data:`KERNELS`) that no other worker is compiling, and loads from the cache what another
    compiled. Nothing else changes: every
    worker imports every module anyway."""
    worker = getattr(config, "workerinput", None)
    if worker is None:  # the controller, or a run without xdist: one process, nothing to share
        return
    first = int(worker["workerid"].removeprefix("gw")) % len(KERNELS)
    left = list(KERNELS[first:] + KERNELS[:first])
    while left:
        for module in list(left):
            with _compiling(module, wait=False) as mine:
                if mine:
                    importlib.import_module(module)
                    left.remove(module)
        if left:  # every one left is another worker's to compile now: wait for the first
            with _compiling(left[0], wait=True):
                importlib.import_module(left.pop(0))


_server: multiprocessing.context.BaseContext | None = None


def _forkserver() -> multiprocessing.context.BaseContext:
    global _server
    if _server is None:
        _server = multiprocessing.get_context("forkserver")
        _server.set_forkserver_preload(PRELOAD)
    return _server


class Forked:
    """A forked ``swarm`` process, with the part of :class:`subprocess.Popen` the tests use.

    ``swarm world|agent ...`` by default (:func:`swarm.cli.procs.main`); ``entry="swarm.cli.main"``
    for the other commands (``swarm run ...``: :func:`swarm.cli.main.main`). ``hide``: top-level
    modules the child cannot import (none of them imported by the fork server).
    """

    def __init__(
        self,
        log: Path,
        args: list[str],
        errors: Path | None = None,
        entry: str = "swarm.cli.procs",
        hide: tuple[str, ...] = (),
    ) -> None:
        self.args = list(args)
        for path in {Path(log), Path(errors or log)}:
            path.write_text("")  # there from the start, as a Popen's output file
        scope = {"__name__": "__swarm__", "log": str(log), "errors": str(errors or log), "args": self.args}
        scope |= {"entry": entry, "hide": tuple(hide)}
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
    """``forked(log, args, errors=None, entry="swarm.cli.procs", hide=())``: ``swarm ARGS``
    (``world ...``, ``agent ...``; ``run ...`` with ``entry="swarm.cli.main"``) forked, its output
    in ``log`` (its stderr in ``errors`` if given). The fork server is one per pytest-xdist worker:
    tests that fork share the ``realtime`` group, whose worker starts it once."""
    return Forked
