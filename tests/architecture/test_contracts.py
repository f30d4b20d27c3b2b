"""The layers of docs/architecture.md §1, enforced: the import-linter contracts of
``pyproject.toml`` (layers, the forbidden solvers of the runtime and the shared layer, no
import circle), the size rule (no module over 500 lines) and the runtime's imports at run
time (a module loaded by ``importlib`` is invisible to a static contract, so one test imports
the runtime for real).

Each rule is also run on a deliberately broken input, which it must reject."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.paths import ROOT

pytest.importorskip("importlinter", reason="import-linter is in the test extra")

#: The size rule of docs/architecture.md §1.
MAX_LINES = 500
#: The contracts of ``pyproject.toml`` by the start of their names.
CONTRACTS = {"layers": "layers:", "solvers": "the runtime and the shared layer",
             "circle": "no import circle"}


def _lint(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` with the contracts of ``root/pyproject.toml`` on ``root/stmpc_verify``."""
    code = "from importlinter.cli import lint_imports_command; lint_imports_command()"
    return subprocess.run([sys.executable, "-c", code, "--no-cache", str(root / "pyproject.toml")],
                          cwd=root, capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": str(root), "PATH": ""})


def test_the_contracts_hold_on_the_package() -> None:
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert f"Contracts: {len(CONTRACTS)} kept, 0 broken." in res.stdout


@pytest.fixture(scope="module")
def copy_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the package and its contracts, broken one edit at a time below."""
    root = tmp_path_factory.mktemp("layers")
    shutil.copytree(ROOT / "stmpc_verify", root / "stmpc_verify",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    return root


@pytest.mark.parametrize("contract,edits", [
    ("layers", [("stmpc_verify.runtime.trigger", "import stmpc_verify.offline.certify.pipeline")]),
    ("layers", [("stmpc_verify.core.design", "from stmpc_verify.runtime import simulate")]),
    ("solvers", [("stmpc_verify.runtime.simulate", "import cvxpy")]),
    ("circle", [("stmpc_verify.core.bisect", "import stmpc_verify.core.design"),
                ("stmpc_verify.core.design", "import stmpc_verify.core.bisect")]),
], ids=["runtime-imports-offline", "core-imports-runtime", "runtime-imports-cvxpy", "circle"])
def test_a_broken_import_breaks_its_contract(copy_root: Path, contract: str,
                                             edits: list[tuple[str, str]]) -> None:
    saved = {}
    for module, line in edits:
        path = copy_root / Path(*module.split(".")).with_suffix(".py")
        saved[path] = path.read_text()
        path.write_text(saved[path] + f"\n{line}  # noqa\n")
    try:
        res = _lint(copy_root)
    finally:
        for path, text in saved.items():
            path.write_text(text)
    assert res.returncode != 0, res.stdout[-2000:]
    broken = res.stdout.split("Broken contracts", 1)[-1]
    assert CONTRACTS[contract] in broken, res.stdout[-2000:]


def _long_modules(root: Path) -> list[str]:
    return [f"{p.relative_to(root)} ({n})" for p in sorted(root.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_LINES]


def test_no_module_over_500_lines() -> None:
    assert _long_modules(ROOT / "stmpc_verify") == []


def test_the_size_rule_sees_a_long_module(tmp_path: Path) -> None:
    (tmp_path / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (tmp_path / "short.py").write_text("x = 1\n" * MAX_LINES)
    assert _long_modules(tmp_path) == [f"long.py ({MAX_LINES + 1})"]


#: Importing these loads no module of the offline side, evidence, tune or the CLI at run time.
RUNTIME = ["stmpc_verify", "stmpc_verify.core.design", "stmpc_verify.core.ocp",
           "stmpc_verify.runtime.trigger", "stmpc_verify.runtime.controllers",
           "stmpc_verify.runtime.simulate", "stmpc_verify.runtime.compare"]
ABOVE = ("stmpc_verify.offline", "stmpc_verify.evidence", "stmpc_verify.tune",
         "stmpc_verify.cli", "stmpc_verify.check")


def _loaded_after_import(modules: list[str]) -> dict[str, list[str]]:
    """The ``stmpc_verify`` modules loaded after importing each of ``modules`` in turn (one
    fresh interpreter)."""
    code = ("import sys, json, importlib\nout = {}\n"
            f"for m in {modules!r}:\n"
            "    importlib.import_module(m)\n"
            "    out[m] = sorted(k for k in sys.modules if k.startswith('stmpc_verify'))\n"
            "print(json.dumps(out))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(res.stdout)


def _above(mods: list[str]) -> list[str]:
    return [m for m in mods if any(m == a or m.startswith(a + ".") for a in ABOVE)]


def test_runtime_loads_nothing_above_it() -> None:
    loaded = _loaded_after_import(RUNTIME)
    for m in RUNTIME:
        assert m in loaded[m]
        assert _above(loaded[m]) == [], f"{m} pulls in {_above(loaded[m])}"


def test_the_runtime_check_sees_an_offline_import() -> None:
    """The detector itself: importing the certify pipeline is reported."""
    loaded = _loaded_after_import(["stmpc_verify.offline.certify"])
    assert "stmpc_verify.offline.certify" in _above(loaded["stmpc_verify.offline.certify"])


def test_certify_evaluates_with_the_numpy_engine_alone() -> None:
    """The mpmath engine is the test oracle of the numpy one (docs/sound-bounds.md §4): a
    certify run, sound levels included, never loads it."""
    code = ("import sys\nfrom stmpc_verify import certify\n"
            f"certify({str(ROOT / 'tests' / 'data' / 'toy-certified.toml')!r})\n"
            "print(sorted(m for m in sys.modules if m == 'mpmath' or m.endswith('interval_mp')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert res.stdout.strip() == "[]"
