"""``python -m vaisdc_mj``."""

import sys

from vaisdc_mj.cli import main

sys.exit(main())
