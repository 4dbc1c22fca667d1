"""``python -m star.paper.baselines``: train a baseline network (``training.main``)."""

import sys

from star.paper.baselines.training import main

sys.exit(main())
