"""`python -m distpatrol`: the command line."""

import sys

from distpatrol.cli import main

sys.exit(main())
