"""``python -m cubex_pin`` runs the ``cubex`` command."""

import sys

from .cli import main

sys.exit(main())
