"""``python -m bayesarm_launch``: the ``bayesarm`` command."""

import sys

from bayesarm_launch import main

sys.exit(main())
