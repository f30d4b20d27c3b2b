"""Models: the contract (:class:`Model`), built-ins and user factories.

``load_model("falcon", params)`` builds a built-in; ``load_model("pkg.mod:factory", params)``
imports a user factory.  See :mod:`stmpc_verify.core.models.base` for the contract.

Import rule for a user factory ``module:factory``: when the scenario was loaded from a file,
that file's folder is searched *first* (a ``mymodel.py`` next to ``my.toml`` works without
setting ``PYTHONPATH``), then the usual ``sys.path``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models.base import Model, path_derivatives
from stmpc_verify.core.models.falcon import FALCON_PARAMS, falcon

BUILTIN_MODELS: dict[str, Callable[..., Model]] = {"falcon": falcon}

__all__ = ["Model", "path_derivatives", "falcon", "FALCON_PARAMS", "BUILTIN_MODELS",
           "load_model", "resolve_factory"]


def _import(mod_name: str, search_dir: str | None):  # noqa: ANN202 - a module
    """Import ``mod_name`` with ``search_dir`` first on the path (then ``sys.path``)."""
    top = mod_name.split(".")[0]
    local = search_dir is not None and (
        (Path(search_dir) / f"{top}.py").is_file() or (Path(search_dir) / top).is_dir())
    if not local:
        return importlib.import_module(mod_name)
    cached = sys.modules.get(top)
    if cached is not None and getattr(cached, "__file__", None) and not Path(
            cached.__file__).resolve().is_relative_to(Path(search_dir).resolve()):
        # another module of that name was imported before: the scenario's folder wins
        for name in [m for m in sys.modules if m == top or m.startswith(top + ".")]:
            del sys.modules[name]
    sys.path.insert(0, str(search_dir))
    try:
        return importlib.import_module(mod_name)
    finally:
        sys.path.remove(str(search_dir))


def resolve_factory(spec: str, where: str = "model.factory",
                    search_dir: str | None = None) -> Callable[..., Model]:
    """Find a model factory by built-in name or ``package.module:factory`` import path.

    Parameters
    ----------
    spec : str
        ``"falcon"`` or ``"package.module:factory"``.
    where : str
        Field named in errors.
    search_dir : str, optional
        Folder searched first for the module (the scenario file's folder).
    """
    if spec in BUILTIN_MODELS:
        return BUILTIN_MODELS[spec]
    if ":" not in spec:
        raise ScenarioError(
            where,
            f"unknown model {spec!r}: use a built-in ({', '.join(BUILTIN_MODELS)}) "
            "or an import path 'package.module:factory'",
        )
    mod_name, _, attr = spec.partition(":")
    try:
        mod = _import(mod_name, search_dir)
    except ImportError as exc:
        raise ScenarioError(where, f"cannot import module {mod_name!r}: {exc}") from None
    factory = getattr(mod, attr, None)
    if factory is None or not callable(factory):
        raise ScenarioError(where, f"module {mod_name!r} has no callable {attr!r}")
    return factory


def load_model(spec: str, params: dict[str, Any] | None = None,
               where: str = "model", search_dir: str | None = None) -> Model:
    """Build and validate a model from its factory spec and parameter overrides
    (``search_dir``: folder searched first for a user module, see the module docstring)."""
    factory = resolve_factory(spec, f"{where}.factory", search_dir)
    try:
        model = factory(**(params or {}))
    except ScenarioError:
        raise
    except TypeError as exc:
        raise ScenarioError(f"{where}.params", f"factory {spec!r} rejected parameters: {exc}") \
            from None
    if not isinstance(model, Model):
        raise ScenarioError(f"{where}.factory", f"{spec!r} returned {type(model).__name__}, "
                            "expected stmpc_verify.core.models.Model")
    return model.validate(where)
