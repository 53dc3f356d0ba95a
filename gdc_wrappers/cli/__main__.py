"""``python -m gdc_wrappers.cli`` runs the ``gdc`` command."""

import sys

from .main import main

sys.exit(main())
