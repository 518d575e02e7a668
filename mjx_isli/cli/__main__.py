"""``python -m mjx_isli.cli ...``: the ``isli`` command."""

import sys

from mjx_isli.cli import main

sys.exit(main())
