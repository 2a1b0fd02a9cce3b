"""Stopping a run at a safe point: a signal asks, the training loop stops at the end of an iteration.

:class:`StopRequest` is the flag; :func:`stop_on_signals` (called by an entry point, never by library
code, since a signal handler is process-wide state) makes SIGINT and SIGTERM set it. While a training
loop runs (:meth:`StopRequest.deferring`), the first signal only sets the flag and the loop finishes the
iteration it is in, lets the hooks take the state (:class:`~torchrl_sail.trainer.CheckpointHook` writes
or keeps a checkpoint) and raises :class:`TrainingInterrupted`. Outside a loop (building the
demonstrations, the final evaluation), or at a second signal, :class:`TrainingInterrupted` is raised at
once, as ``KeyboardInterrupt`` would be.

``chain`` signals (submitit's preemption signal) stop the run the same way, then call the handler that
was installed before (submitit's, which requeues the job and exits) once the run has written its state.

Examples:
    >>> import signal
    >>> from torchrl_sail.trainer.interrupt import StopRequest, TrainingInterrupted
    >>> stop = StopRequest()
    >>> with stop.deferring():
    ...     stop.request(signal.SIGTERM)   # what the handler does during a loop: only the flag
    >>> stop.requested, stop.exit_code
    (True, 143)
"""
from __future__ import annotations

import contextlib
import signal
from typing import Callable, Iterator

__all__ = ["StopRequest", "TrainingInterrupted", "stop_on_signals"]


class TrainingInterrupted(BaseException):
    """A run stopped by a signal. A ``BaseException`` (as ``KeyboardInterrupt``), so that no
    ``except Exception`` on the way swallows it.

    Attributes:
        signum: the signal's number.
        iteration: the iteration the trainer's state is at (None: raised outside a training loop).
        results: the run's results so far, set by whoever has them on the way up (None: none yet).
        checkpoints: the :class:`~torchrl_sail.trainer.CheckpointHook` objects holding a state to write.
    """

    def __init__(self, signum: int, iteration: int | None = None) -> None:
        self.signum, self.iteration = int(signum), iteration
        self.results: dict | None = None
        self.checkpoints: list = []
        super().__init__(f"interrupted by {self.signal_name}" + ("" if iteration is None else f" at iteration {iteration}"))

    @property
    def signal_name(self) -> str:
        return _name(self.signum)

    @property
    def exit_code(self) -> int:
        """``128 + signum``, the shell's code for a process ended by that signal (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


def _name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class StopRequest:
    """The flag a signal sets and a training loop reads at the end of each iteration.

    :attr:`signum` is the first signal's number (None: none). :meth:`request` is what a handler calls:
    inside :meth:`deferring` the first request only sets the flag; otherwise (or at a second request) it
    raises :class:`TrainingInterrupted` at once. :meth:`after_stop` runs the callbacks registered with
    :meth:`on_stopped` (the chained handlers), once, after the run has saved its state.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._deferring = 0
        self._then: list[Callable[[], None]] = []
        self._shield: tuple = ()  # the signals stop_on_signals handles that a whole process group receives

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def exit_code(self) -> int | None:
        return None if self.signum is None else 128 + self.signum

    @contextlib.contextmanager
    def deferring(self) -> Iterator["StopRequest"]:
        """While inside, a first signal waits for the loop's next safe point."""
        self._deferring += 1
        try:
            yield self
        finally:
            self._deferring -= 1

    def request(self, signum: int) -> None:
        if self._deferring and self.signum is None:
            self.signum = int(signum)
            return
        if self.signum is None:
            self.signum = int(signum)
        raise TrainingInterrupted(signum)

    def check(self, iteration: int) -> None:
        """Raise :class:`TrainingInterrupted` at ``iteration`` if a stop was requested."""
        if self.signum is not None:
            raise TrainingInterrupted(self.signum, iteration)

    @contextlib.contextmanager
    def shielding_children(self) -> Iterator[None]:
        """While inside, the signals a whole process group receives (SIGINT from a terminal's Ctrl-C; the
        chained preemption signal, which Slurm sends to every process of a job) are ignored, so that worker
        processes started inside (a multi-process collector's) ignore them for their life: the run then stops
        as one, at its safe point, and shuts its workers down itself. The handlers are back on exit; a
        signal that arrives inside is lost. Nothing happens unless :func:`stop_on_signals` is active, in
        the main thread."""
        import threading

        if not self._shield or threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {s: signal.signal(s, signal.SIG_IGN) for s in self._shield}
        try:
            yield
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    def on_stopped(self, callback: Callable[[], None]) -> None:
        self._then.append(callback)

    def after_stop(self) -> None:
        """The chained handlers, once (submitit's requeue); nothing when none was registered."""
        then, self._then = self._then, []
        for callback in then:
            callback()


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest, signals=(signal.SIGINT, signal.SIGTERM), chain=()) -> Iterator[StopRequest]:
    """Make ``signals`` and ``chain`` call ``stop.request`` while inside; restore the previous handlers on exit.

    For a ``chain`` signal the previous handler (when it is a callable, e.g. submitit's requeue) is
    registered with :meth:`StopRequest.on_stopped`, so the entry point calls it after the run's state is
    written. Call from the main thread of an entry point only.
    """
    previous, chained = {}, set()

    def handler(signum, frame):
        if signum in chain and signum not in chained and callable(previous.get(signum)):
            chained.add(signum)
            prev = previous[signum]
            stop.on_stopped(lambda: prev(signum, None))
        stop.request(signum)

    group_wide = tuple(s for s in (*signals, *chain) if s != signal.SIGTERM)  # SIGTERM must still end a worker
    try:
        for s in (*signals, *chain):
            previous[s] = signal.signal(s, handler)
        stop._shield = group_wide
        yield stop
    finally:
        stop._shield = ()
        for s, prev in previous.items():
            signal.signal(s, prev)
