"""The command-line layer: thin; parses arguments, calls one function per subcommand and maps
errors to exit codes (:mod:`.main`). Each subcommand lives in a module of its own
(:mod:`.certify`, :mod:`.simulate`, :mod:`.falsify`, :mod:`.tune`); :mod:`.common` holds what
they share and :mod:`.progress` the stderr display.
"""

from stmpc_verify.cli.app import EXIT_INPUT, EXIT_INTERNAL, EXIT_NOT_CERTIFIED, EXIT_OK, main

__all__ = ["EXIT_INPUT", "EXIT_INTERNAL", "EXIT_NOT_CERTIFIED", "EXIT_OK", "main"]
