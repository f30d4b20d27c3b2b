"""Every function and class of the public API has a numpydoc docstring: a summary, a
``Parameters`` section naming every parameter, and a ``Returns`` section where something is
returned (in the manner of python-control's docstring test)."""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

#: The public API: the names each module exports in ``__all__``.
PUBLIC_MODULES = ["stmpc_verify", "stmpc_verify.offline.certify", "stmpc_verify.offline.design",
                  "stmpc_verify.tune", "stmpc_verify.evidence"]
#: Further public names: module -> names (modules without ``__all__``).
PUBLIC_NAMES = {
    "stmpc_verify.core.design": ["Design", "make_design", "wbar_gain", "ConstantEvidence"],
    "stmpc_verify.runtime.simulate": ["simulate"],
    "stmpc_verify.runtime.compare": ["run_compare"],
    "stmpc_verify.core.error": ["ErrorFrame"],
}


def _public() -> list[tuple[str, object]]:
    out = []
    for mod_name in PUBLIC_MODULES:
        mod = importlib.import_module(mod_name)
        out += [(f"{mod_name}.{n}", getattr(mod, n)) for n in mod.__all__]
    for mod_name, names in PUBLIC_NAMES.items():
        mod = importlib.import_module(mod_name)
        out += [(f"{mod_name}.{n}", getattr(mod, n)) for n in names]
    return [(n, o) for n, o in out if inspect.isfunction(o) or inspect.isclass(o)]


def numpydoc_problems(obj: object) -> list[str]:
    """What is missing from ``obj``'s docstring (empty when it is complete)."""
    doc = inspect.getdoc(obj) or ""
    if not doc.strip():
        return ["no docstring"]
    if inspect.isclass(obj):
        return []
    problems = []
    sig = inspect.signature(obj)  # type: ignore[arg-type]
    params = [p for p in sig.parameters if p not in ("self", "cls")
              and sig.parameters[p].kind not in (inspect.Parameter.VAR_POSITIONAL,
                                                 inspect.Parameter.VAR_KEYWORD)]
    if params:
        if not re.search(r"^Parameters\n-{5,}", doc, re.M):
            problems.append("no Parameters section")
        else:
            section = doc.split("Parameters", 1)[1]
            for p in params:
                if not re.search(rf"(^|[ ,]){re.escape(p)}([ ,:]|$)", section, re.M):
                    problems.append(f"parameter {p!r} not documented")
    ret = sig.return_annotation
    if ret not in (inspect.Signature.empty, None, "None") and not re.search(
            r"^(Returns|Yields)\n-{5,}", doc, re.M):
        problems.append("no Returns section")
    return problems


@pytest.mark.parametrize("name,obj", _public(), ids=[n for n, _ in _public()])
def test_public_docstring_is_numpydoc(name: str, obj: object) -> None:
    assert numpydoc_problems(obj) == [], name


def test_the_checker_finds_a_missing_section() -> None:
    def f(a: int, b: int) -> int:
        """Add."""
        return a + b

    def g(a: int) -> int:
        """Add one.

        Parameters
        ----------
        a : int
        """
        return a + 1

    assert numpydoc_problems(f) == ["no Parameters section", "no Returns section"]
    assert numpydoc_problems(g) == ["no Returns section"]
