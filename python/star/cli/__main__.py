"""`python -m star.cli`: the `star` command line (as `python -m star`)."""

import sys

from star.cli import main

sys.exit(main())
