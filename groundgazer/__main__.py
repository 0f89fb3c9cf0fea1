"""``python -m groundgazer`` runs the command line."""

from __future__ import annotations

import sys

from groundgazer.cli import main

sys.exit(main())
