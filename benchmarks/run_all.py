"""Run every benchmark of this folder, each in its own subprocess.

    python benchmarks/run_all.py [--quick] [--only NAME] [--out FILE.json]

The same runner as ``loganalytics bench`` (see benchmarks/README.md for the protocol and the targets).
"""

import sys

from loganalytics.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
