"""`python -m orchestrator` is the `rrmpc` command."""

import sys

from orchestrator.cli import main

sys.exit(main())
