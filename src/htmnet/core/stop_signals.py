"""SIGTERM outside the Trainer's own handlers: one line and exit status 143, never a silent end.

A scheduler stops a job with SIGTERM (SLURM at preemption and at the time limit; ``kill`` and
``scancel`` by default). While Lightning's loops run, its handlers and
:class:`htmnet.train.preemption.PreemptionCheckpoint` answer it by saving the current step.
Before that (the start-up: composing the config, building the data and the network, Lightning's
own set-up and checkpoint restore), after it (the test's results being written) and between a
sweep's jobs, :data:`stop_handler` does, once the entry point has installed it
(:func:`htmnet.app.cli.run_entry_point`): it raises :class:`RunStopped` with where the run stands
(:attr:`StopHandler.standing`), which the entry point prints as one line before it exits with
status 128 + 15. A result file being written when the signal comes is finished first
(:meth:`StopHandler.held`), so that it is whole.

The Trainer takes the signal over by itself: it installs its handlers over this one as it starts
and puts this one back as it ends. It also calls the handler it replaced after its own, which is
this one; called so (it is then not the installed handler), this one does nothing.

SIGUSR1 (SLURM's warning signal, ``sbatch --signal=USR1@90``) is left alone here: Lightning's SLURM
environment installs its requeue handler on it only where no other handler is set.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

from htmnet.core.errors import RunStopped

Standing = str | Callable[[], str]
"""Where a run stands if it stops now, with ``{signal}`` for the signal's name (``"training stopped by {signal}
before its first step; nothing was saved: run it again"``), or the function that says it when the signal comes."""


class StopHandler:
    """The handler of SIGTERM outside the Trainer: :class:`RunStopped` at :attr:`standing`, or held in :meth:`held`."""

    def __init__(self) -> None:
        self.standing: Standing = "stopped by {signal}"
        self._holding = False
        self._held: int | None = None

    def install(self, standing: Standing) -> None:
        """Handle SIGTERM from now on in this process (its main thread: only there can Python handle signals)."""
        self.standing = standing
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self)

    def stop(self, signum: int) -> RunStopped:
        """The :class:`RunStopped` for ``signum`` at the run's current standing."""
        standing = self.standing() if callable(self.standing) else self.standing
        return RunStopped(standing.format(signal=signal.Signals(signum).name), signum)

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if signal.getsignal(signum) is not self:
            return  # called by the Trainer's handlers after their own: they stop the run where it is safe
        if self._holding:
            self.hold(signum)
            return
        raise self.stop(signum)

    def hold(self, signum: int) -> None:
        """Stop with ``signum`` once the :meth:`held` block in progress has finished (a signal that the Trainer
        took but did not act on: one at the test's end)."""
        self._held = signum

    @contextmanager
    def held(self) -> Iterator[None]:
        """Hold a signal that arrives inside the block until the block has finished (a result file is written
        whole), then raise its :class:`RunStopped` with the standing the block left."""
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            received, self._held = self._held, None
        if received is not None:
            raise self.stop(received)

    @contextmanager
    def standing_during(self, standing: Standing) -> Iterator[None]:
        """:attr:`standing` for the block (which may change it as it goes), the one before it afterwards
        (a sweep's job, then the sweep between its jobs)."""
        before, self.standing = self.standing, standing
        try:
            yield
        finally:
            self.standing = before


stop_handler = StopHandler()
"""This process's handler (one per process, as the signal's disposition is)."""
