"""``python -m singularity_osc.cli``."""

import sys

from singularity_osc.cli import main

sys.exit(main())
