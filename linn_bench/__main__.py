"""``python -m linn_bench``: the ``linn-bench`` command line."""

import sys

from linn_bench.cli import main

sys.exit(main())
