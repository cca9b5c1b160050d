"""``python -m jadsumo.cli``: the ``jadsumo`` command."""

import sys

from jadsumo.cli.entry import main

sys.exit(main())
