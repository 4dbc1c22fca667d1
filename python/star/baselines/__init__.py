"""Former home of star.paper.baselines, kept so that ``python -m star.baselines`` (the
command recorded in every shipped baseline network's metadata and in
models/baselines/README.md) still runs. New code imports star.paper.baselines."""

from star.paper.baselines import *  # noqa: F403
from star.paper.baselines import __all__  # noqa: F401
