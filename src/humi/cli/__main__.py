"""``python -m humi.cli``: the ``humi`` console script."""

import sys

from humi.cli.main import main

sys.exit(main())
