"""``python -m star.baselines``: the same command as ``python -m star.paper.baselines``."""

import sys

from star.paper.baselines.training import main

sys.exit(main())
