"""``python -m graph_opt``: see :mod:`graph_opt.commands.entry_points`."""

import sys

from graph_opt.commands.entry_points import main

sys.exit(main())
