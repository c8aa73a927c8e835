"""``python -m limbtrack`` runs the command-line tool."""

import sys

from limbtrack.cli import main

sys.exit(main())
