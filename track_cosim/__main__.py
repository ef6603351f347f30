"""``python -m track_cosim`` is ``track-cosim``."""

import sys

from .cli import main

sys.exit(main())
