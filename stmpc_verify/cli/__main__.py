"""``python -m stmpc_verify.cli``: the console script."""

import sys

from stmpc_verify.cli import main

sys.exit(main())
