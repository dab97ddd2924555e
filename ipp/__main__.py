"""``python -m ipp``: the ``ipp`` command (:mod:`ipp.cli`), for an environment whose scripts folder is not on PATH."""

import sys

from ipp.cli import main

sys.exit(main())
