"""`python -m orchestrator` is the `rrmpc` command."""

import sys

from rrmpc.orchestrator.cli import main

sys.exit(main())
