"""Report figures from a certificate (matplotlib, Agg canvas; PNG bytes).

Every figure is drawn from the certificate's data alone, so ``stmpc-verify report`` can
re-render a report without re-running anything.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from stmpc_verify.core.certificate import Certificate

_DPI = 110
_MAP_LABELS = {"A3.sharp": "A3", "H1.consistent": "H1", "H2.consistent": "H2",
               "H3.consistent": "H3", "H4.toolkit": "H4",
               "A2.region": "A2 (region radius, capped by H4)"}
_COLORS = {"A3.sharp": "tab:blue", "H1.consistent": "tab:orange", "H2.consistent": "tab:purple",
           "H3.consistent": "tab:brown", "H4.toolkit": "tab:red", "A2.region": "tab:gray"}


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, bbox_inches="tight",
                metadata={"Software": None})
    return buf.getvalue()


def fig_rmap(cert: Certificate) -> bytes | None:
    """Which of A3, H1, H2, H3, H4, A2 hold over ``(r, eta)`` (``d`` fixed)."""
    m = cert.quantities.get("rmap")
    if not m:
        return None
    r = np.asarray(m["r"])
    eta = np.asarray(m["eta"])
    holds = {k: np.array([[ch == "1" for ch in row] if isinstance(row, str) else row
                          for row in v], bool) for k, v in m["holds"].items()}
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D

    n_fail = sum((~v).astype(int) for v in holds.values())
    q = cert.quantities
    d = float(q["d"])
    x = r - d
    fig = Figure(figsize=(7.2, 4.6))
    ax = fig.add_subplot()
    n = len(holds)
    reds = [(1.0, 0.92 - 0.7 * k / n, 0.85 - 0.75 * k / n) for k in range(1, n + 1)]
    cmap = ListedColormap([(0.55, 0.85, 0.55)] + reds)
    norm = BoundaryNorm(np.arange(-0.5, n + 1.0), cmap.N)
    im = ax.pcolormesh(x, np.log10(eta), n_fail, cmap=cmap, norm=norm, shading="nearest")
    ax.set_xscale("log")
    cb = fig.colorbar(im, ax=ax, ticks=range(n + 1))
    cb.set_label("checks failing (green: all hold)")
    R, E = np.meshgrid(x, np.log10(eta))

    handles = []
    for k, v in holds.items():
        if v.any() and (~v).any():
            ax.contour(R, E, v.astype(float), levels=[0.5], colors=_COLORS.get(k, "k"),
                       linewidths=1.6)
        handles.append(Line2D([], [], color=_COLORS.get(k, "k"),
                              label=f"{_MAP_LABELS.get(k, k)} boundary"
                              + ("" if v.any() and (~v).any() else
                                 (" (holds everywhere)" if v.all() else " (fails everywhere)"))))
    if q.get("eta", 0) > 0:
        ax.plot([q["r"] - d], [math.log10(q["eta"])], marker="*", ms=14, color="k",
                linestyle="none", label="this design")
        handles.append(Line2D([], [], marker="*", ms=10, color="k", linestyle="none",
                              label=f"design (r = {q['r']:.3g}, eta = {q['eta']:.3g})"))
    ev = cert.evidence or {}
    for key, style, what in (("eta_max", "--", "eta_max (certified)"),
                             ("eta_falsified", ":", "eta_falsified (falsifier)")):
        v = ev.get(key)
        if v:
            ax.axhline(math.log10(v), color="k", ls=style, lw=1.2)
            handles.append(Line2D([], [], color="k", ls=style, label=f"{what} = {v:.3g}"))
    admissible = bool((n_fail == 0).any())
    if not admissible:
        ax.text(0.5, 0.5, "empty: no (r, eta) in this range\nmakes every check hold",
                transform=ax.transAxes, ha="center", va="center", fontsize=11,
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.5"})
    ax.set_xlabel(f"r - d  (P-norm of the error; terminal radius r, d fixed = {d:.4g})")
    ax.set_ylabel("log10 eta  (eta: bound on ||G w||_2, units of dx/dt)")
    ax.set_title("Checks over (r, eta): green = admissible region" if admissible
                 else "Checks over (r, eta): admissible region is empty")
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=2, framealpha=0.9)
    return _png(fig)


def fig_delta_min(cert: Certificate) -> bytes | None:
    """``delta_min`` in every reading against ``eta``, with the thresholds H1 and A3 need."""
    c = cert.quantities.get("delta_min_curve")
    if not c:
        return None
    q = cert.quantities
    eta = np.asarray(c["eta"])
    fig = Figure(figsize=(7.2, 4.4))
    ax = fig.add_subplot()
    styles = {"gronwall": ("Gronwall (consistent)", "-"),
              "paper-linexp": ("linear-exp (consistent)", "--"),
              "paper-literal": ("paper-literal (printed, eta^2)", ":"),
              "lognorm": ("log-norm mu (consistent)", "-.")}
    for k, (lab, ls) in styles.items():
        if k not in c:
            continue
        y = np.array([np.nan if v is None else v for v in c[k]], float)
        ax.loglog(eta, y, ls, label=lab, lw=1.8)
    T, alpha = q["T"], q["alpha"]
    ax.axhline(T, color="k", lw=0.8, label=f"cap T = {T:g} s")
    ax.axhline((1 - alpha) * T, color="tab:orange", lw=0.8, ls="-.",
               label="H1 needs (1 - alpha) T")
    ln = -2 * math.log(alpha)
    if q.get("c_star"):
        ax.axhline(ln / q["c_star"], color="tab:blue", lw=0.8, ls="-.",
                   label="A3 (c*) needs 2 ln(1/alpha)/c*")
    if q.get("c"):
        ax.axhline(ln / q["c"], color="tab:cyan", lw=0.8, ls="-.",
                   label="A3 (c) needs 2 ln(1/alpha)/c")
    ds = (q.get("closed_form_inputs") or {}).get("delta_s")
    if ds:
        ax.axhline(ds, color="tab:red", lw=1.0, ls=(0, (4, 2)),
                   label=f"sensor period delta_s = {ds:g} s (trigger.grid; the conditions "
                         "use delta floored to it)")
    if q.get("eta", 0) > 0:
        ax.axvline(q["eta"], color="k", ls="--", lw=0.8, label=f"design eta = {q['eta']:.3g}")
    if q.get("eta_max_closed_form"):
        ax.axvline(q["eta_max_closed_form"], color="tab:green", lw=1.2,
                   label=f"eta_max (closed forms) = {q['eta_max_closed_form']:.3g}")
    ax.set_xlabel("eta (bound on ||G w||_2, units of dx/dt)")
    ax.set_ylabel("delta_min (s), uncapped")
    ax.set_title("Lemma 2: minimum inter-trigger time")
    ax.legend(fontsize=7, loc="best")
    ax.grid(True, which="both", alpha=0.3)
    return _png(fig)


def legend_overlaps(ax: Any, leg: Any, renderer: Any) -> bool:
    """Whether the legend ``leg`` covers any of ``ax``'s data: a line's path crossing its box
    or a scatter point inside it (display coordinates)."""
    box = leg.get_window_extent(renderer)
    for line in ax.get_lines():
        path = line.get_transform().transform_path(line.get_path())
        if path.intersects_bbox(box, filled=False):
            return True
    for coll in ax.collections:
        offsets = np.asarray(coll.get_offsets(), float)
        if offsets.size:
            x, y = coll.get_offset_transform().transform(offsets).T
            if ((x >= box.x0) & (x <= box.x1) & (y >= box.y0) & (y <= box.y1)).any():
                return True
    return False


def place_legend(fig: Figure, ax: Any, **kw: Any) -> Any:
    """The legend at matplotlib's ``loc="best"``; where every place inside the axes covers
    data, below the axes instead (outside the plot, so it covers nothing)."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    leg = ax.legend(loc="best", **kw)
    canvas.draw()
    if legend_overlaps(ax, leg, canvas.get_renderer()):
        leg.remove()
        leg = ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                        **{k: v for k, v in kw.items() if k != "ncol"})
    return leg


def fig_lipschitz(cert: Certificate) -> bytes | None:
    """Lipschitz constants along the reference, against the set-wide values and the paper."""
    fig = draw_lipschitz(cert)
    return None if fig is None else _png(fig)


def draw_lipschitz(cert: Certificate) -> Figure | None:
    """The figure of :func:`fig_lipschitz` (legend placed by :func:`place_legend`)."""
    lip = cert.quantities.get("lipschitz") or {}
    prof = lip.get("profile")
    if not prof:
        return None
    t = np.asarray(prof["t"])
    fig = Figure(figsize=(7.2, 4.0))
    ax = fig.add_subplot()
    for k, lab in (("LP", "L_P (P-norm)"), ("l2", "l_2"), ("mu", "mu_P (log-norm)")):
        if k in prof:
            ax.plot(t, prof[k], label=f"{lab} at x_d(t)")
    lp = lip.get("LP", {})
    for key, ls, lab in (("sampled_set", "--", "L_P sampled max over the set"),
                         ("sound_set", "-.", "L_P sound bound over the set")):
        if lp.get(key) is not None:
            ax.axhline(lp[key], ls=ls, color="tab:blue", lw=1, label=f"{lab} = {lp[key]:.3g}")
    if lip.get("paper"):
        ax.axhline(lip["paper"], color="tab:red", lw=1.2, label=f"paper l_f = {lip['paper']:g}")
    used = lip.get("used", {})
    if used.get("value") is not None:
        ax.axhline(used["value"], color="k", lw=0.8, ls=":",
                   label=f"L used by the trigger = {used['value']:.3g}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("constant (1/s)")
    ax.set_title("Lipschitz constants along the reference")
    ax.grid(True, alpha=0.3)
    place_legend(fig, ax, fontsize=7)
    return fig


_PAIRS = ((0, 1), (2, 5), (3, 4))


def fig_ellipsoid(cert: Certificate, names: list[str] | None = None) -> bytes | None:
    """Projections of ``X_r`` with the sampled points of ``V_dot + E`` (green <= 0, red > 0)
    and the worst-case points (black crosses)."""
    fig = draw_ellipsoid(cert, names)
    return None if fig is None else _png(fig)


def draw_ellipsoid(cert: Certificate, names: list[str] | None = None) -> Figure | None:
    """The figure of :func:`fig_ellipsoid` (legend placed by :func:`place_legend`)."""
    q = cert.quantities
    P = np.asarray(q["P"], float)
    n = P.shape[0]
    if n < 2:
        return None
    r = float(q["r"])
    S = np.linalg.inv(P)
    names = names or q.get("state_names") or [f"e{i}" for i in range(n)]
    units = q.get("state_units") or [""] * n
    names = [f"e_{nm} ({u})" if u else f"e_{nm}" for nm, u in zip(names, units, strict=False)]
    pairs = [p for p in _PAIRS if max(p) < n] or [(0, 1)]
    reg = q.get("region") or {}
    pts = np.asarray(reg.get("plot_points", []), float)
    vals = np.asarray(reg.get("plot_values", []), float)
    worst = np.asarray(reg.get("worst_points", []), float)
    wvals = np.asarray(reg.get("worst_values", []), float)
    fig = Figure(figsize=(10, 3.5))
    th = np.linspace(0, 2 * np.pi, 200)
    for k, (i, j) in enumerate(pairs):
        ax = fig.add_subplot(1, len(pairs), k + 1)
        Sij = S[np.ix_([i, j], [i, j])]
        C = np.linalg.cholesky(Sij)
        ring = r * C @ np.vstack([np.cos(th), np.sin(th)])
        ax.plot(ring[0], ring[1], "k-", lw=1.2, label="projection of X_r")
        if pts.ndim == 2 and pts.shape[1] == n:
            if vals.size == pts.shape[0]:
                good = vals <= 0
                ax.scatter(pts[good, i], pts[good, j], s=4, c="tab:green", alpha=0.5,
                           label="V_dot + E <= 0")
                ax.scatter(pts[~good, i], pts[~good, j], s=6, c="tab:red", alpha=0.8,
                           label="V_dot + E > 0")
            else:
                ax.scatter(pts[:, i], pts[:, j], s=4, c="tab:gray", alpha=0.5, label="samples")
        if worst.ndim == 2 and worst.shape[1] == n:
            bad = wvals > 0 if wvals.size == worst.shape[0] else np.zeros(len(worst), bool)
            if (~bad).any():
                ax.scatter(worst[~bad, i], worst[~bad, j], marker="x", s=30, c="k",
                           label="worst point found (<= 0)")
            if bad.any():
                ax.scatter(worst[bad, i], worst[bad, j], marker="X", s=60, c="tab:red",
                           edgecolors="k", label="worst point found (> 0: violation)")
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.set_aspect("auto")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Terminal set X_r = {{||e||_P <= {r:.3g}}} ({q.get('frame', '')} frame)")
    fig.tight_layout()
    place_legend(fig, fig.axes[0], fontsize=6)
    return fig


def fig_eig_P(cert: Certificate) -> bytes | None:
    """Eigenvalues of the design's ``P`` (and of the paper's ``P`` when given)."""
    q = cert.quantities
    fig = Figure(figsize=(6, 3.4))
    ax = fig.add_subplot()
    ev = np.sort(np.asarray(q["eig_P"], float))
    x = np.arange(ev.size)
    ax.bar(x - 0.2, ev, width=0.4, label="design P")
    if q.get("paper_P") is not None:
        pe = np.sort(np.linalg.eigvalsh(np.asarray(q["paper_P"], float)))
        if not np.allclose(pe, ev):
            ax.bar(x + 0.2, pe, width=0.4, label="paper's P")
    ax.set_yscale("log")
    ax.set_xlabel("eigenvalue index (ascending)")
    ax.set_ylabel("eigenvalue of P (V = x_e^T P x_e, mixed units)")
    ax.set_title("Eigenvalues of P")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    return _png(fig)


def all_figures(cert: Certificate, names: list[str] | None = None) -> dict[str, Any]:
    """``{file stem: (caption, png bytes)}`` of every figure that has data."""
    figs = {
        "fig-rmap": ("Which conditions hold over (r, eta), d fixed; the star is this design.",
                     fig_rmap(cert)),
        "fig-delta-min": ("delta_min against eta in every reading, with the levels H1 and A3 "
                          "need.", fig_delta_min(cert)),
        "fig-lipschitz": ("Lipschitz constants along the reference against the set-wide values "
                          "and the paper's l_f.", fig_lipschitz(cert)),
        "fig-ellipsoid": ("Projections of the terminal ellipsoid with sampled points of "
                          "V_dot + E and the worst-case points.", fig_ellipsoid(cert, names)),
        "fig-eig-P": ("Eigenvalues of P.", fig_eig_P(cert)),
    }
    return {k: v for k, v in figs.items() if v[1] is not None}
