"""``python -m track_cosim.sweep`` is ``track-cosim sweep``."""

import sys

from .command import main

sys.exit(main())
