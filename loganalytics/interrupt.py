"""Ctrl-C and SIGTERM always end a command with one line, no partial output, and status 128 + signal.

SIGINT exits 130 and SIGTERM 143 (the shell's convention), both with one ``error:`` line. Python
delivers SIGINT as KeyboardInterrupt only between bytecodes, and an exception raised while a
garbage-collection callback runs (JAX registers one) is printed as "Exception ignored" and
dropped, so a long JAX compile or solve could swallow the signal and run on. :func:`interruptible`
keeps the normal path (the exception unwinds, temporary outputs are removed, ``main()`` prints the
line) and adds two backstops: a swallowed interrupt ends the process at once, and a process still
alive ``grace`` seconds after the signal is ended by a watchdog. Both print the one ``error:``
line and exit without unwinding; they remove the temporaries of the atomic writes in progress
first (a write into one may still be running on another thread, so a temporary can rarely
remain, as after SIGKILL; it is never read as an output, and the next write into that directory
removes it: :func:`loganalytics.atomic.remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sys
import threading
from collections.abc import Iterator

from loganalytics.errors import EXIT_INTERRUPTED

#: The signals handled, with the word each one's error line uses.
SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so every cleanup path that handles one handles both."""


def exit_code(signum: int) -> int:
    """The exit status after ``signum``: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(signum)


def message(signum: int) -> str:
    """The one line printed after ``signum``."""
    return f"error: {SIGNALS.get(signum, 'interrupted')}; no partial output was written"


@dataclasses.dataclass
class Received:
    """Which handled signal arrived first during an :func:`interruptible` block (None: none did)."""

    signum: int | None = None

    @property
    def exit_code(self) -> int:
        return exit_code(self.signum) if self.signum is not None else EXIT_INTERRUPTED


def hard_exit(signum: int = signal.SIGINT) -> None:
    """Remove the open atomic-write temporaries, print the signal's line and end the process now
    (no unwinding, no interpreter teardown)."""
    from loganalytics.atomic import remove_open_temporaries

    with contextlib.suppress(Exception):
        remove_open_temporaries()
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    os.write(2, (message(signum) + "\n").encode())
    os._exit(exit_code(signum))


@contextlib.contextmanager
def interruptible(grace: float = 10.0) -> Iterator[Received]:
    """Install the SIGINT/SIGTERM handling above for the duration of the block (main thread only).

    Yields a :class:`Received` that says which signal arrived, for the caller's exit status.
    """
    received = Received()
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    timers: list[threading.Timer] = []

    def on_signal(signum, frame):
        if received.signum is None:
            received.signum = signum
            timer = threading.Timer(grace, hard_exit, args=(signum,))
            timer.daemon = True
            timer.start()
            timers.append(timer)
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    def on_unraisable(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):  # the signal's exception swallowed by a callback
            hard_exit(received.signum or signal.SIGINT)
        previous_hook(unraisable)

    previous = {signum: signal.signal(signum, on_signal) for signum in SIGNALS}
    previous_hook = sys.unraisablehook
    sys.unraisablehook = on_unraisable
    try:
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        sys.unraisablehook = previous_hook
        for timer in timers:
            timer.cancel()


def exit_process(code: int) -> None:
    """``sys.exit(code)``, except after a signal: then skip interpreter teardown, where XLA's worker
    threads can crash the process (SIGSEGV instead of the signal's status) after an interrupted JAX call."""
    if code in (exit_code(s) for s in SIGNALS):
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
