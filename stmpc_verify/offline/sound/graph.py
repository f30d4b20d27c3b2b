"""The CasADi instruction list re-traced for the sound levels: ``fabs`` cut into symbols or
replaced by signed branches, and the sufficient ``C^1`` test built on it
(docs/sound-region.md §4, §5; docs/sound-bounds.md §7)."""

from __future__ import annotations

from typing import Any

import casadi as ca


class PreconditionError(ValueError):
    """A precondition of the ray-wise bound does not hold (docs/sound-region.md §3, §5)."""


class NotC1Error(PreconditionError):
    """``g`` is not shown to be continuously differentiable in ``e`` (docs/sound-region.md §5)."""


#: Non-smooth operations that break ``g in C^1`` (fabs is checked by §5, the others refused).
REFUSED = {ca.OP_SIGN: "sign", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax",
            ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_FMOD: "fmod"}


def rebuild(f: ca.Function, mode: str) -> tuple[list, ca.SX, list, list, list]:
    """Re-trace the instruction list of the ``SX`` function ``f`` (one scalar output).

    ``mode = "cut"``: every ``fabs`` output becomes a fresh symbol ``w_k`` and every later use
    of its argument a fresh symbol ``alpha_k`` (docs/sound-region.md §5). ``mode = "sign"``:
    ``fabs(a_k)`` becomes ``sigma_k a_k`` with a fresh symbol ``sigma_k`` (§4). Returns the input
    symbols, the output expression, the new symbols, the arguments ``a_k`` (``alpha_k`` in
    ``cut`` mode) and the argument expressions (in ``cut`` mode in the inputs and the symbols
    of earlier ``fabs``).  ``mode = "branch"``: as ``"sign"``, but ``sign(a_k)`` is accepted
    and becomes ``sigma_k``, and every ``fabs`` / ``sign`` of one argument shares one
    ``sigma_k`` (the smooth branches of docs/sound-bounds.md §7).
    """
    ins = [ca.SX.sym(f"i{i}", f.sparsity_in(i)) for i in range(f.n_in())]
    reg: dict[int, ca.SX] = {}
    out = ca.SX.zeros(f.sparsity_out(0))
    syms, args, srcs = [], [], []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        a = f.instruction_input(k)
        o = f.instruction_output(k)
        if op == ca.OP_INPUT:
            reg[o[0]] = ins[a[0]].nz[a[1]]
        elif op == ca.OP_OUTPUT:
            out.nz[o[1]] = reg[a[0]]
        elif op == ca.OP_CONST:
            reg[o[0]] = ca.SX(float(f.instruction_constant(k)))
        elif mode == "branch" and op in (ca.OP_FABS, ca.OP_SIGN):
            x = reg[a[0]]
            j = next((i for i, y in enumerate(args) if ca.is_equal(x, y, 64)), None)
            if j is None:
                j = len(syms)
                syms.append(ca.SX.sym(f"sigma{j}"))
                args.append(x)
                srcs.append(x)
            reg[o[0]] = syms[j] * x if op == ca.OP_FABS else syms[j]
        elif op in REFUSED:
            raise NotC1Error(f"operation {REFUSED[op]} in V_dot + E")
        elif op == ca.OP_FABS and mode == "cut":
            w = ca.SX.sym(f"w{len(syms)}")
            al = ca.SX.sym(f"alpha{len(args)}")
            syms.append(w)
            args.append(al)
            srcs.append(reg[a[0]])
            reg[a[0]] = al
            reg[o[0]] = w
        elif op == ca.OP_FABS:
            sg = ca.SX.sym(f"sigma{len(syms)}")
            syms.append(sg)
            args.append(reg[a[0]])
            srcs.append(reg[a[0]])
            reg[o[0]] = sg * reg[a[0]]
        elif len(a) == 1 or a[1] < 0:
            reg[o[0]] = ca.SX.unary(op, reg[a[0]])
        else:
            reg[o[0]] = ca.SX.binary(op, reg[a[0]], reg[a[1]])
    return ins, out, syms, args, srcs


def check_c1(g: ca.Function) -> dict[str, Any]:
    """Sufficient check that ``g`` is ``C^1`` in its inputs (docs/sound-region.md §5).

    Every ``fabs(a)`` is cut into symbols ``w = |a|`` and ``alpha = a``; the gradient of ``g``
    jumps across ``a = 0`` only through ``dG/dw``, so ``g`` is ``C^1`` when ``dG/dw`` is
    structurally zero at ``alpha = w = 0`` (as for the damping ``|u| u``). ``sign``, ``fmin``,
    ``fmax``, ``floor``, ``ceil``, ``fmod`` are refused.

    Parameters
    ----------
    g : casadi.Function
        ``SX`` function with one scalar output.

    Returns
    -------
    dict
        ``{"fabs": number of fabs operations, "c1": True}``.

    Raises
    ------
    NotC1Error
        When the check does not pass (the offending operation is named).
    """
    _, G, ws, alphas, _ = rebuild(g, "cut")
    for k, (w, al) in enumerate(zip(ws, alphas, strict=True)):
        dG = ca.gradient(G, w)
        dG0 = ca.simplify(ca.substitute(dG, ca.vertcat(w, al), ca.DM.zeros(2)))
        if not dG0.is_zero():
            raise NotC1Error(f"fabs number {k} of V_dot + E enters with a slope that does not "
                             "vanish where its argument is 0 (g is not shown C^1)")
    return {"fabs": len(ws), "c1": True}
