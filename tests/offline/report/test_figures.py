"""No legend covers its plot's data (issue 24): for the Lipschitz and the ellipsoid figures of
shipped certificates, no point of any line (densified between its vertices) and no scatter
point lies inside a legend's box, in display coordinates. The oracle is independent of
:func:`stmpc_verify.offline.report.figures.legend_overlaps`; the old placement (``upper
right`` inside the axes) is the broken variant and is caught."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report import figures
from tests.paths import ROOT

CASES = ["paper-case1", "paper-case1-reach", "paper-case2-offset"]
DRAW = {"lipschitz": figures.draw_lipschitz, "ellipsoid": figures.draw_ellipsoid}


def covered(fig) -> list[str]:  # noqa: ANN001
    """Data of ``fig`` under a legend box: ``"<axes>: <artist label>"`` per hit."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    hits = []
    for k, ax in enumerate(fig.axes):
        legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None]
        for leg in legends:
            b = leg.get_window_extent(renderer)

            def inside(p: np.ndarray, b=b) -> np.ndarray:  # noqa: ANN001
                return (p[:, 0] > b.x0) & (p[:, 0] < b.x1) & (p[:, 1] > b.y0) & (p[:, 1] < b.y1)

            for line in ax.get_lines():
                v = line.get_transform().transform(np.column_stack(line.get_data()))
                t = np.linspace(0, 1, 60)[:, None]
                dense = np.vstack([a + t * (c - a) for a, c in zip(v[:-1], v[1:], strict=True)]
                                  or [v])
                if inside(dense).any():
                    hits.append(f"axes {k}: {line.get_label()}")
            for coll in ax.collections:
                off = np.asarray(coll.get_offsets(), float)
                if off.size and inside(coll.get_offset_transform().transform(off)).any():
                    hits.append(f"axes {k}: {coll.get_label()}")
    return hits


@pytest.fixture(scope="module")
def certs():  # noqa: ANN201
    return {n: load_certificate(ROOT / "certificates" / f"{n}.json") for n in CASES}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("kind", sorted(DRAW))
def test_no_legend_covers_data(certs, case: str, kind: str) -> None:  # noqa: ANN001
    fig = DRAW[kind](certs[case])
    assert any(a.get_legend() for a in fig.axes)
    assert covered(fig) == []


def test_the_old_placement_is_caught(certs, monkeypatch) -> None:  # noqa: ANN001
    """Broken variant: the legend fixed in the upper right of the axes (the ellipsoid figure's
    old place) covers data in these figures, and the test above would fail."""
    def upper_right(fig, ax, **kw):  # noqa: ANN001,ANN003,ANN202
        return ax.legend(loc="upper right", **kw)

    monkeypatch.setattr(figures, "place_legend", upper_right)
    hits = [covered(d(certs["paper-case1"])) for d in DRAW.values()]
    assert all(hits), hits
