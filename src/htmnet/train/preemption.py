"""A run stopped by the scheduler keeps the step it reached and says where it is.

SLURM sends ``SIGTERM`` before it preempts a job or ends it at its time limit, and ``SIGUSR1``
ahead of that when asked to warn (``sbatch --signal=USR1@90``). :class:`PreemptionCheckpoint`
handles both during ``trainer.fit``: the step in progress finishes, its whole training state is
saved to ``checkpoints/last.ckpt`` (atomically, through the Trainer's checkpoint plugin, at the
point of the epoch where Lightning's own step checkpoints are taken, so a resume from it is
exact), Lightning's loops stop, and :func:`stopped_by_signal` turns that into
:class:`RunStopped`: the entry point prints one line naming the checkpoint and exits with
status 128 + the signal's number (143 for SIGTERM), never 0, so a scheduler does not count the
job as done.

On the epoch's last batch the epoch's validation runs first and ``last.ckpt`` is the epoch
checkpoint, as a step checkpoint there would skip that validation on resume. A signal during
the model set-up or the sanity check stops the run before any step, and one during the test
after the fit leaves the fit's checkpoints; the line then says so.

Under SLURM, Lightning's own ``SLURMEnvironment(auto_requeue=True)`` (installed by
:func:`htmnet.app.pipeline.build_trainer`) also answers ``SIGUSR1``: it requeues the job
(``scontrol requeue``), which restarts in the same run folder and resumes there
(docs/reliability-notes.md).
"""
from __future__ import annotations

import signal
from pathlib import Path
from types import FrameType
from typing import Any

import lightning as L

from htmnet.core.errors import RunStopped

PREEMPTION_SIGNALS = (signal.SIGTERM, signal.SIGUSR1)
"""The signals that stop a run with its current step saved."""


class PreemptionCheckpoint(L.Callback):
    """On SIGTERM / SIGUSR1 during the fit: save the current step to ``path`` and stop the run.

    Args:
        path: the checkpoint to write, the run's ``checkpoints/last.ckpt`` (what ``ckpt_path=``
            and ``sweep.resume=`` resume from).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.received: int | None = None
        self.saved_step: int | None = None
        self._trainer: L.Trainer | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        previous = self._previous.get(signum)
        if callable(previous):  # Lightning's handlers: its SIGTERM flag, under SLURM its requeue on SIGUSR1
            previous(signum, frame)
        self.received = signum
        if self._trainer is not None:
            self._trainer._signal_connector.received_sigterm = True  # Lightning's loops stop where it is safe

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # after Lightning has installed its own handlers (Trainer._run), which are kept and called first
        self._trainer = trainer
        for signum in PREEMPTION_SIGNALS:
            self._previous[signum] = signal.getsignal(signum)
            signal.signal(signum, self._handle)

    def _restore_handlers(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        self._previous = {}
        self._trainer = None

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        if self.received is None or batch_idx + 1 >= trainer.num_training_batches:
            return  # nothing received, or the epoch's last batch: its validation and epoch checkpoint come first
        trainer.save_checkpoint(self.path)
        self.saved_step = trainer.global_step

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._restore_handlers()

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException) -> None:
        self._restore_handlers()

    def saved_current_step(self, trainer: L.Trainer) -> bool:
        """Whether ``path`` holds the state of the trainer's current step (saved here or as the epoch checkpoint)."""
        if self.saved_step == trainer.global_step:
            return True
        return any(getattr(callback, "_last_global_step_saved", None) == trainer.global_step
                   and Path(getattr(callback, "_last_checkpoint_saved", "") or "") == self.path
                   for callback in trainer.checkpoint_callbacks)


def stopped_by_signal(trainer: L.Trainer, fitting: bool, resume: str | None = None) -> RunStopped:
    """The :class:`RunStopped` to raise for a signal the Trainer received in ``trainer.fit`` (``fitting``) or
    ``trainer.test`` (its ``SIGTERMException``, or a signal as the fit ended); ``resume``: the override that
    resumes it (a sweep's ``sweep.resume=``), by default ``ckpt_path=`` the saved checkpoint."""
    callback = next((c for c in trainer.callbacks if isinstance(c, PreemptionCheckpoint)), None)
    signum = callback.received if callback is not None and callback.received is not None else signal.SIGTERM
    name = signal.Signals(signum).name
    folder = Path(trainer.default_root_dir)
    resume = resume or (f"ckpt_path={callback.path}" if callback is not None else None)
    if not fitting:
        message = f"stopped by {name} during the test after training; the trained checkpoints are in {folder}"
    elif callback is not None and callback.saved_current_step(trainer):
        message = (f"training stopped by {name} at step {trainer.global_step}; its whole state is saved in "
                   f"{callback.path}: resume with {resume}")
    elif callback is not None and callback.path.is_file():
        message = (f"training stopped by {name} before step {trainer.global_step} was saved; resume from the last "
                   f"save with {resume}")
    else:
        message = f"training stopped by {name} before any checkpoint was written (in {folder})"
    return RunStopped(message, signum)
