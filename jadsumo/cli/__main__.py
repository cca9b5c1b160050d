"""``python -m jadsumo.cli``: the ``jadsumo`` command."""

import sys

from jadsumo.cli.commands import main

sys.exit(main())
