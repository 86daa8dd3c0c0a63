"""``python -m thermomap``."""

import sys

from thermomap.cli.main import main

sys.exit(main())
