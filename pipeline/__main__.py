"""``python -m exanav.pipeline`` runs the exanav command line."""

import sys

from exanav.pipeline.cli import main

sys.exit(main())
