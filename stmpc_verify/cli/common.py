"""What the subcommands share: the default output folder, the run options of ``simulate``,
``compare`` and ``falsify``, the scenario with its ``--set`` overrides, and the design taken
from a certificate or computed (the only place where the CLI layer hands the offline side's
design to the runtime as data; docs/architecture.md §2)."""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem, build

#: Where every subcommand writes without ``--out`` (untracked, listed in .gitignore).
WORK_DIR = Path("stmpc-verify-out")


# -- paths, checked before any work -------------------------------------------------------------
def _probe_write(folder: Path) -> str | None:
    """Why a file cannot be created in the existing folder ``folder`` (``None``: it can): a
    real temporary file is created and removed, so a read-only file system or a folder the
    user may not write is found even when ``os.access`` would say yes (as for root)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".stmpc-verify-probe-", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(name)
    return None


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """An output folder, checked before any computation: an existing writable folder, or one
    that can be created (its nearest existing parent is a writable folder); never a file.

    Parameters
    ----------
    path : str or Path
        The folder a command will write to (``--out`` or its default).
    option : str
        The option named in the message.

    Returns
    -------
    Path
        ``path`` as a ``Path`` (nothing is created).

    Raises
    ------
    ScenarioError
        One line naming ``option`` and the reason (exit status 2).
    """
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ScenarioError(option, f"{p} exists and is not a folder")
        why = _probe_write(p)
        if why is not None:
            raise ScenarioError(option, f"cannot write in {p}: {why}")
        return p
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ScenarioError(option, f"cannot create {p}: {parent} is a file, not a folder")
    why = _probe_write(parent)
    if why is not None:
        raise ScenarioError(option, f"cannot create {p}: cannot write in {parent}: {why}")
    return p


def check_output_file(path: str | Path, option: str = "--out") -> Path:
    """A file a command will write (its folder checked by :func:`check_output_dir`): an
    existing folder in its place is an error.

    Parameters
    ----------
    path : str or Path
        The file.
    option : str
        The option named in the message.

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        One line naming ``option`` and the reason.
    """
    p = Path(path)
    if p.is_dir():
        raise ScenarioError(option, f"{p} is a folder; the command writes a file there")
    check_output_dir(p.parent, option)
    return p


def check_input_file(path: str | Path, option: str) -> Path:
    """An input file, checked before any computation: it exists, is a regular file and can be
    opened for reading.

    Parameters
    ----------
    path : str or Path
        The file (a certificate, a replay file, a compare.json, ...).
    option : str
        The option or argument named in the message.

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        One line naming ``option`` and the reason.
    """
    return _check_input(Path(path), option, folder=False)


def check_input_dir(path: str | Path, option: str) -> Path:
    """An input folder (``levers --reuse``): it exists, is a folder and can be listed.

    Parameters
    ----------
    path : str or Path
        The folder.
    option : str
        The option named in the message.

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        One line naming ``option`` and the reason.
    """
    return _check_input(Path(path), option, folder=True)


def _check_input(p: Path, option: str, folder: bool) -> Path:
    if not p.exists():
        raise ScenarioError(option, f"{p} does not exist")
    if folder and not p.is_dir():
        raise ScenarioError(option, f"{p} is not a folder")
    if not folder and p.is_dir():
        raise ScenarioError(option, f"{p} is a folder, not a file")
    try:
        if folder:
            next(iter(os.scandir(p)), None)
        else:
            with open(p, "rb"):
                pass
    except OSError as exc:
        raise ScenarioError(option, f"cannot read {p}: {exc.strerror or exc}") from None
    return p


# -- shared options ----------------------------------------------------------------------------
def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: scenario)")
    p.add_argument("--eta", type=float, default=None,
                   help="disturbance bound ||n||_2 <= eta of plant and trigger (default: scenario)")
    p.add_argument("--seed", type=int, default=None, help="disturbance seed (default: scenario)")
    p.add_argument("--backend", default=None,
                   help="OCP backend: ipopt, fatrop, sqp, fast (sqp with a "
                   "Gauss-Newton Hessian and IPOPT fallback)")
    p.add_argument("--certificate", default=None, metavar="CERT",
                   help="take the design from this certificate JSON")
    p.add_argument("--set", dest="updates", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. --set lipschitz.use=paper (repeatable)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (default: one line per controller run)")


def parse_updates(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise ScenarioError("--set", f"expected KEY=VALUE, got {it!r}")
        key, val = it.split("=", 1)
        try:
            out[key.strip()] = json.loads(val)
        except json.JSONDecodeError:
            out[key.strip()] = val
    return out


def load_run_problem(args: argparse.Namespace) -> Problem:
    """The scenario of ``args`` with its ``--set`` overrides, built."""
    from stmpc_verify.core.scenario import load_scenario

    sc = load_scenario(args.scenario)
    updates = parse_updates(args.updates)
    if updates:
        sc = sc.with_updates(updates)
    return build(sc)


def load_design(problem: Problem, certificate: str | None) -> Design:
    """Design from a certificate (checked against the scenario's sha256) or computed."""
    if certificate is None:
        from stmpc_verify.offline.design import design_from_scenario

        return design_from_scenario(problem)
    from stmpc_verify.core.certificate import load_certificate

    cert = load_certificate(certificate)
    sha = problem.scenario.sha256()
    if cert.scenario_sha256 != sha:
        raise ScenarioError("certificate", f"issued for scenario sha256 {cert.scenario_sha256}, "
                            f"not for this scenario ({sha})")
    data = cert.quantities.get("design")
    if not isinstance(data, dict):
        raise ScenarioError("certificate", "has no quantities.design")
    if "wbar_gain" not in data and {"P", "frame"} <= set(data):
        # a record from before wbar_gain: derive it from P exactly (shared layer, no offline)
        from stmpc_verify.core.design import wbar_gain

        data = {**data, "wbar_gain": wbar_gain(problem, np.asarray(data["P"], float),
                                               str(data["frame"]))}
    try:
        return Design.from_data(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError("certificate", f"quantities.design is malformed: {exc}") from None


def check_run_floats(args: argparse.Namespace) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ScenarioError("--duration", f"must be a finite number > 0, got {args.duration}")
    from stmpc_verify.core.scenario import ETA_LIMIT

    if args.eta is not None and not (math.isfinite(args.eta) and 0 <= args.eta <= ETA_LIMIT):
        raise ScenarioError("--eta", f"must be a finite number in [0, {ETA_LIMIT:g}] (a bound "
                            f"on ||G w||_2 in the units of dx/dt), got {args.eta}")
    if args.seed is not None and args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")


def check_duration(args: argparse.Namespace, problem: Problem) -> None:
    """``--duration`` within the plant-step limit of a scenario (bad input, not a MemoryError)."""
    from stmpc_verify.core.scenario import MAX_PLANT_STEPS

    if args.duration is not None:
        steps = args.duration / problem.scenario.simulation.plant_step
        if steps > MAX_PLANT_STEPS:
            raise ScenarioError("--duration", f"{steps:.3g} plant steps; at most "
                                f"{MAX_PLANT_STEPS:g} (the log would not fit in memory)")
