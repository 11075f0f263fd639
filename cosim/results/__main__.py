"""``python -m cosim.results status|export FOLDER``: the command of cosim/results/cli.py."""

import sys

from .cli import main

sys.exit(main())
