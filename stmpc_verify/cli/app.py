"""Command-line interface: thin; one function per subcommand, errors mapped to exit codes.

Exit status (a script can rely on it):

* 0 -- success (``certify``: certified);
* 1 -- ``certify``: not certified or inconclusive (never used for an error);
* 2 -- bad input (:class:`ScenarioError`: one line naming the field and the reason; a file
  that is not UTF-8, empty, or not TOML/JSON is bad input too);
* 3 -- internal error: a solver failure that escaped its stage (:class:`SolverError`) or any
  other exception (a bug). One line on stderr and the path of a log file holding the
  traceback (in ``--out`` when given, else in the system's temporary directory).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import textwrap
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.version import __version__

EXIT_OK, EXIT_NOT_CERTIFIED, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3

_COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None],
                           Callable[[argparse.Namespace], int], str]] = {}


def command(name: str, help_: str):  # noqa: ANN201
    """Register ``(configure, run)`` for a subcommand (used by the modules that own them)."""

    def deco(pair):  # noqa: ANN001,ANN202
        _COMMANDS[name] = (pair[0], pair[1], help_)
        return pair

    return deco


# -- scenarios / show ----------------------------------------------------------------------------
def _cfg_scenarios(p: argparse.ArgumentParser) -> None:
    pass


def _run_scenarios(args: argparse.Namespace) -> int:
    from stmpc_verify.core.scenario import builtin_scenarios

    items = builtin_scenarios()
    width = max(map(len, items), default=0) + 2
    for name, desc in items.items():
        print(f"{name:<{width}}{desc}")
    return EXIT_OK


def _cfg_show(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file")
    p.add_argument("--json", action="store_true", help="print JSON instead of TOML")


def _run_show(args: argparse.Namespace) -> int:
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario

    sc = load_scenario(args.scenario)
    build(sc)  # the model-dependent checks: a scenario that cannot be built is not shown
    if args.json:
        print(json.dumps(sc.to_data(), indent=2))
    else:
        print(f"# resolved scenario {sc.name!r}, sha256 {sc.sha256()}")
        print(annotate_derived(sc.to_toml()), end="")
    return EXIT_OK


def annotate_derived(toml_text: str) -> str:
    """The resolved scenario's TOML with a comment on each value of ``r``, ``alpha``, ``d`` in
    ``[terminal]`` that binary floating point made long (the one derived from the other two,
    e.g. ``alpha = d / r = 0.16 / 0.2`` is stored as ``0.7999999999999999``): the value is
    printed exactly as stored (its shortest round-trip form), and the comment says why and
    what the file would give to store the short value."""
    out, table = [], None
    for line in toml_text.splitlines(keepends=True):
        if line.startswith("["):
            table = line.strip()
        key, sep, val = line.partition(" = ")
        if table == "[terminal]" and sep and key in ("r", "alpha", "d"):
            try:
                v = float(val)
            except ValueError:
                v = None
            if v is not None and float(f"{v:.15g}") != v:
                line = (f"{line.rstrip()}  # stored as computed (d = alpha r in binary floating "
                        f"point); {key} = {v:.15g} in the file would store {float(f'{v:.15g}')!r}"
                        "\n")
        out.append(line)
    return "".join(out)


command("scenarios", "list the built-in scenarios")((_cfg_scenarios, _run_scenarios))
command("show", "print the resolved scenario (TOML, or --json)")((_cfg_show, _run_show))


def _load_plugins() -> None:
    """Import the modules that register further subcommands (certify, simulate, ...)."""
    import importlib

    for mod in ("stmpc_verify.cli.certify", "stmpc_verify.cli.simulate", "stmpc_verify.cli.tune",
                "stmpc_verify.cli.falsify"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help layout, wrapped at spaces only: a word, a path or an option with hyphens
    (``stmpc-verify-out/tune-<scenario>``) is never split across lines."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        text = self._whitespace_matcher.sub(" ", text).strip()
        return textwrap.wrap(text, width, break_long_words=False, break_on_hyphens=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        text = self._whitespace_matcher.sub(" ", text).strip()
        return textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent,
                             break_long_words=False, break_on_hyphens=False)


def build_parser() -> argparse.ArgumentParser:
    """The console script's parser: every registered subcommand, help wrapped at spaces."""
    _load_plugins()
    parser = argparse.ArgumentParser(
        prog="stmpc-verify", formatter_class=HelpFormatter,
        description="Certify and tune self-triggered MPC (STMPC) designs.",
        epilog="exit status: 0 ok / certified, 1 not certified or inconclusive, 2 bad input "
               "(one line naming the field), 3 internal error (one line and the path of a log "
               "file with the traceback)")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (cfg, _run, help_) in _COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_, formatter_class=HelpFormatter)
        cfg(p)
    return parser




def write_error_log(args: argparse.Namespace | None, argv: Sequence[str] | None) -> Path:
    """Write the current exception's traceback to a log file and return its path.

    The file goes to ``args.out`` when the subcommand has one (created if needed), else to the
    system's temporary directory; a failure to write there falls back to the latter.
    """
    stamp = time.strftime("%Y%m%dT%H%M%S")
    text = (f"stmpc-verify {__version__}, python {sys.version.split()[0]}\n"
            f"argv: {list(sys.argv[1:] if argv is None else argv)}\n\n"
            f"{traceback.format_exc()}")
    out = getattr(args, "out", None) if args is not None else None
    for folder in ([Path(out)] if out else []) + [Path(tempfile.gettempdir())]:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f"stmpc-verify-error-{stamp}-", suffix=".log",
                                        dir=folder)
            with open(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            return Path(name)
        except OSError:
            continue
    raise OSError("cannot write an error log anywhere")  # pragma: no cover


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``stmpc-verify`` console script (exit codes: module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_INPUT
    _cfg, run, _help = _COMMANDS[args.command]
    try:
        return run(args)
    except ScenarioError as exc:
        print(f"stmpc-verify: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("stmpc-verify: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - every other failure is exit 3, never 1
        kind = "solver error" if isinstance(exc, SolverError) else "internal error"
        log = write_error_log(args, argv)
        first = (str(exc).strip().splitlines() or [""])[0]
        print(f"stmpc-verify: {kind}: {type(exc).__name__}: {first} (traceback in {log})",
              file=sys.stderr)
        return EXIT_INTERNAL
