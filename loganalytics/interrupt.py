"""Ctrl-C that always ends a command with one line and status 130, even inside native code.

Python delivers SIGINT as KeyboardInterrupt only between bytecodes, and an exception raised while
a garbage-collection callback runs (JAX registers one) is printed as "Exception ignored" and
dropped, so a long JAX compile or solve could swallow Ctrl-C and run on. :func:`interruptible`
keeps the normal path (KeyboardInterrupt unwinds, temporary outputs are removed, ``main()``
prints the line) and adds two backstops: a swallowed interrupt ends the process at once, and a
process still alive ``grace`` seconds after Ctrl-C is ended by a watchdog. Both print the one
``error:`` line and exit 130 without unwinding; they remove the temporaries of the atomic writes
in progress first (a write into one may still be running on another thread, so a temporary
``.<name>.*.tmp`` can rarely remain, as after SIGKILL; it is never read as an output).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from loganalytics.errors import EXIT_INTERRUPTED

MESSAGE = b"error: interrupted; no partial output was written\n"


def hard_exit() -> None:
    """Remove the open atomic-write temporaries, print the interrupt line and end the process now
    (no unwinding, no interpreter teardown)."""
    from loganalytics.atomic import remove_open_temporaries

    with contextlib.suppress(Exception):
        remove_open_temporaries()
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    os.write(2, MESSAGE)
    os._exit(EXIT_INTERRUPTED)


@contextlib.contextmanager
def interruptible(grace: float = 10.0) -> Iterator[None]:
    """Install the SIGINT handling above for the duration of the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    timers: list[threading.Timer] = []

    def on_sigint(signum, frame):
        if not timers:
            timer = threading.Timer(grace, hard_exit)
            timer.daemon = True
            timer.start()
            timers.append(timer)
        raise KeyboardInterrupt

    def on_unraisable(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):  # Ctrl-C swallowed by a callback
            hard_exit()
        previous_hook(unraisable)

    previous_handler = signal.signal(signal.SIGINT, on_sigint)
    previous_hook = sys.unraisablehook
    sys.unraisablehook = on_unraisable
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        sys.unraisablehook = previous_hook
        for timer in timers:
            timer.cancel()


def exit_process(code: int) -> None:
    """``sys.exit(code)``, except after an interrupt: then skip interpreter teardown, where XLA's
    worker threads can crash the process (SIGSEGV instead of status 130) after an interrupted JAX call."""
    if code == EXIT_INTERRUPTED:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
