"""`python -m star`: the `star` command line."""

import sys

from star.cli import main

sys.exit(main())
