"""``python -m tune.cli``: the ``robustwalk`` command."""

import sys

from . import main

sys.exit(main())
