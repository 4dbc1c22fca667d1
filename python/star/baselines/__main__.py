"""``python -m star.baselines``: train a baseline network (star.baselines.training.main)."""

import sys

from star.baselines.training import main

sys.exit(main())
