"""Stages of a stream that run at once: a thread ahead of the caller, a thread behind it.

``predict.py camera=`` / ``recording=`` captures, completes and writes frames. One after the
other, the network waits while a frame is captured and written; here capture runs in a thread
ahead of the network (:func:`read_ahead`) and writing in a thread behind it (:class:`WriteBehind`),
each joined to the caller by a bounded queue of ``capacity`` items:

* **order**: one thread per stage and first-in first-out queues, so items are written in the
  order they were captured;
* **back-pressure**: a full queue blocks the stage that feeds it, so a slow stage slows the ones
  before it and memory holds at most ``2 * capacity + 3`` items in flight (one in each stage's
  hands and ``capacity`` in each queue), never the whole stream;
* **errors and Ctrl-C**: an error of the capture thread is raised in the caller at its place in
  the order (after the items captured before it); the caller stopping (an error, Ctrl-C, which
  Python raises in the main thread only) stops the capture thread; :meth:`WriteBehind.close`
  writes what was handed over before it returns, so every file is whole.

``capacity=0`` runs the stage in the caller's thread, one item after the other: the reference the
concurrent run is checked against.
"""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")
_END = object()
POLL_S = 0.05
"""How often a thread blocked on a full queue looks whether it was told to stop."""


def read_ahead(items: Iterable[T], capacity: int, name: str = "capture") -> Iterator[T]:
    """Yield ``items`` in order, iterated by a thread up to ``capacity`` items ahead of the caller.

    The thread's error is raised here after the items before it. Closing this iterator (the
    caller's loop ended early) stops the thread and closes ``items`` in it. ``capacity=0``:
    ``items`` is iterated here.
    """
    if capacity < 0:
        raise ValueError(f"capacity must be >= 0, got {capacity}")
    if capacity == 0:
        yield from items
        return
    slots: queue.Queue = queue.Queue(capacity)
    stop = threading.Event()

    def offer(entry) -> bool:
        while not stop.is_set():
            try:
                slots.put(entry, timeout=POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        iterator = iter(items)
        try:
            for item in iterator:
                if not offer((item, None)):
                    return
            offer((_END, None))
        except BaseException as error:  # noqa: BLE001 (re-raised in the caller, KeyboardInterrupt included)
            offer((_END, error))
        finally:
            close = getattr(iterator, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name=name, daemon=True)
    thread.start()
    try:
        while True:
            item, error = slots.get()
            if error is not None:
                raise error
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        thread.join()


class WriteBehind(Generic[T]):
    """Calls ``write(item)`` for every :meth:`submit`-ted item, in order, in a thread.

    :meth:`submit` blocks while ``capacity`` items wait (back-pressure) and raises the thread's
    error, if one happened, instead of taking more; :meth:`close` waits until everything handed
    over is written (or the error), then raises that error. ``written`` counts the items
    written. ``capacity=0``: ``write`` is called in :meth:`submit`.
    """

    def __init__(self, write: Callable[[T], None], capacity: int, name: str = "writing") -> None:
        if capacity < 0:
            raise ValueError(f"capacity must be >= 0, got {capacity}")
        self._write = write
        self.written = 0
        self._failed = False
        self._failure: BaseException | None = None
        self._slots: queue.Queue | None = None
        self._thread = None
        if capacity > 0:
            self._slots = queue.Queue(capacity)
            self._thread = threading.Thread(target=self._drain, name=name, daemon=True)
            self._thread.start()

    def _drain(self) -> None:
        while (item := self._slots.get()) is not _END:
            if not self._failed:  # after a failure the rest is taken and dropped, so submit never blocks for ever
                try:
                    self._write(item)
                    self.written += 1
                except BaseException as error:  # noqa: BLE001 (raised in the caller)
                    self._failed, self._failure = True, error

    def _raise_failure(self) -> None:
        if self._failure is not None:
            failure, self._failure = self._failure, None
            raise failure

    def submit(self, item: T) -> None:
        self._raise_failure()
        if self._slots is None:
            self._write(item)
            self.written += 1
        else:
            self._slots.put(item)

    def close(self) -> None:
        """Write what was submitted, end the thread, raise its error (once)."""
        if self._thread is not None:
            thread, self._thread = self._thread, None
            self._slots.put(_END)
            thread.join()
        self._raise_failure()
