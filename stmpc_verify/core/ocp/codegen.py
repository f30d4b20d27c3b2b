"""C code generation of the OCP's stage functions, compiled once per machine and cached.

CasADi generates C for the functions the SQP backends call; the system C compiler builds a
shared library in :func:`cache_dir`, keyed by the SHA-256 of the generated source, the
compiler flags and the compiler path, so a changed formulation never loads stale code.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import casadi as ca

from stmpc_verify.core.io import atomic_write_text, atomic_write_with

#: gcc flags for the generated code (-O1: -O3 and -march=native gained < 10 % on the
#: benchmark, see benchmarks/ocp_solve.py --levers).
CFLAGS: tuple[str, ...] = ("-O1", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Folder of the compiled-code cache.

    Returns
    -------
    pathlib.Path
        ``$STMPC_VERIFY_CACHE`` or ``~/.cache/stmpc-verify/ocp``.
    """
    env = os.environ.get("STMPC_VERIFY_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "stmpc-verify" / "ocp"


def compiled_functions(functions: list[ca.Function], tag: str,
                       cflags: tuple[str, ...] = CFLAGS) -> dict[str, ca.Function] | None:
    """Generate C for ``functions``, compile it once and load it.

    Parameters
    ----------
    functions : list of casadi.Function
        The functions (the first-order reverse derivative of the first is added, as
        CasADi's SQP method may ask for it).
    tag : str
        File-name prefix of the library.
    cflags : tuple of str, optional
        Compiler flags (part of the cache key).

    Returns
    -------
    dict or None
        ``name -> casadi.external`` of each function; ``None`` if no compiler is available or
        the cache is not writable (a warning says why).
    """
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        return None
    gen = ca.CodeGenerator(f"{tag}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    gen.add(functions[0].reverse(1))
    src = gen.dump()
    key = hashlib.sha256((src + " ".join(cflags) + cc).encode()).hexdigest()[:20]
    folder = cache_dir()
    so = folder / f"{tag}_{key}.so"
    if not so.exists():
        try:
            c_file = atomic_write_text(folder / f"{tag}_{key}.c", src)

            def _compile(tmp: Path) -> None:
                subprocess.run([cc, *cflags, str(c_file), "-o", str(tmp), "-lm"], check=True,
                               capture_output=True)

            atomic_write_with(so, _compile)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", b"") or b""
            warnings.warn(f"compiling the OCP functions failed ({exc}; "
                          f"{detail.decode(errors='replace')[:300]}); the SQP backends run on "
                          "CasADi's virtual machine (slower, same results)", RuntimeWarning,
                          stacklevel=3)
            return None
    return {f.name(): ca.external(f.name(), str(so)) for f in functions}
