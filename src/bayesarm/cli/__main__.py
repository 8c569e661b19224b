"""``python -m bayesarm.cli``: the ``bayesarm`` command."""

import sys

from bayesarm.cli.commands import main

sys.exit(main())
