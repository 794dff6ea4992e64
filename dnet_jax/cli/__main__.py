"""``python -m dnet_jax.cli``: the ``dnet`` command."""

import sys

from . import main

sys.exit(main())
