"""``python -m stmpc_verify``: the console script."""

import sys

from stmpc_verify.cli import main

sys.exit(main())
