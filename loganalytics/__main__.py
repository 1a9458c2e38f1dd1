import sys

from loganalytics.cli import main

sys.exit(main())
