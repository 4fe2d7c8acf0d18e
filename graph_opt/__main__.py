"""``python -m graph_opt``: see :mod:`graph_opt.cli`."""

import sys

from graph_opt.cli import main

sys.exit(main())
