import sys

try:
    from loganalytics.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line is still importing: one line, like main()'s
    sys.stderr.write("error: interrupted; no partial output was written\n")
    sys.exit(130)

from loganalytics.interrupt import exit_process  # noqa: E402

exit_process(main())
