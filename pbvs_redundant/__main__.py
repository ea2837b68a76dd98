"""``python -m pbvs_redundant`` is the ``pbvs-redundant`` command."""

import sys

from .cli import main

sys.exit(main())
