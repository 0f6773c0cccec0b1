"""``python -m suitcase_jax.cli ...``: the same as the ``suitcase-jax`` command."""

import sys

from . import main

sys.exit(main())
