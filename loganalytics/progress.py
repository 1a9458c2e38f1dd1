"""Progress bars for long library calls: on stderr, and only where someone watches a terminal.

A rich bar on a pipe prints its redraws and, when it stops, a blank line, which breaks the CLI's
"one ``error:`` line" contract for scripts reading stderr; so :func:`bar` is silent unless stderr
is a terminal.
"""

from __future__ import annotations

import sys


def bar(*columns, enabled: bool = True, transient: bool = True):
    """A ``rich.progress.Progress`` on stderr, disabled unless ``enabled`` and stderr is a terminal."""
    from rich.console import Console
    from rich.progress import Progress

    return Progress(*columns, console=Console(stderr=True), transient=transient,
                    disable=not (enabled and sys.stderr.isatty()))
