import signal
import sys

from loganalytics.interrupt import SIGNALS, exit_code, message

_early: list[int] = []


def _on_early_signal(signum, frame):
    _early.append(signum)
    raise KeyboardInterrupt


for _signum in SIGNALS:  # a signal while the command line is still importing: one line, like main()'s
    signal.signal(_signum, _on_early_signal)
try:
    from loganalytics.cli import main
except KeyboardInterrupt:
    _signum = _early[0] if _early else signal.SIGINT
    sys.stderr.write(message(_signum) + "\n")
    sys.exit(exit_code(_signum))

from loganalytics.interrupt import exit_process  # noqa: E402

exit_process(main())
