"""``python -m optimise`` is ``python -m optimise.run``."""

import sys

from .run import main

sys.exit(main())
