"""Progress on stderr (issue 11): one plain line per stage with its time when not a terminal,
nothing with quiet; the stage timer records a failing stage too."""

from __future__ import annotations

import io
import re

import pytest

from stmpc_verify.cli.progress import Progress
from stmpc_verify.core.stages import Stages


def test_plain_one_line_per_stage_with_its_time() -> None:
    buf = io.StringIO()          # not a terminal: "auto" picks plain lines
    prog = Progress("auto", stream=buf, prefix="certify")
    assert prog.mode == "plain"
    st = Stages(prog)
    for name in ("problem", "terminal", "lipschitz"):
        with st.stage(name, f"doing {name}"):
            pass
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3
    for name, line in zip(("problem", "terminal", "lipschitz"), lines, strict=True):
        assert re.fullmatch(rf"\[certify\] {name}\s+\d+\.\d s  doing {name}", line), line
    assert set(st.timings) == {"problem", "terminal", "lipschitz"}


def test_quiet_prints_nothing_and_still_times() -> None:
    buf = io.StringIO()
    st = Stages(Progress("quiet", stream=buf))
    with st.stage("h5", "OCP"):
        pass
    assert buf.getvalue() == "" and "h5" in st.timings


def test_failing_stage_is_reported_and_timed() -> None:
    calls: list[tuple[str, str, float | None]] = []
    st = Stages(lambda s, t, sec: calls.append((s, t, sec)))
    with pytest.raises(RuntimeError), st.stage("region", "A2"):
        raise RuntimeError("solver blew up")
    assert calls[0] == ("region", "A2", None)
    assert calls[1][:2] == ("region", "A2 -- FAILED") and calls[1][2] >= 0
    assert "region" in st.timings


def test_rich_mode_prints_done_lines_and_keeps_brackets() -> None:
    buf = io.StringIO()
    prog = Progress("rich", stream=buf)
    st = Stages(prog)
    with st.stage("closed-forms", "eta_max, [r, eta] map"):
        pass
    prog.close()
    out = buf.getvalue()
    assert "done" in out and "closed-forms" in out and "[r, eta] map" in out
