"""`python -m fjr_drake.cli ...`: the `fjr` command."""

import sys

from fjr_drake.cli.main import main

sys.exit(main())
