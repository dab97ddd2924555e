"""``python -m ipp.bench``: see :mod:`ipp.bench.cli`."""

import sys

from ipp.bench.cli import main

sys.exit(main())
