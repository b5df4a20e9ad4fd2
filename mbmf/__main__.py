"""``python -m mbmf``: the command-line tool (:mod:`mbmf.cli`)."""

import sys

from mbmf.cli import main

sys.exit(main())
