"""The stage timer of long work (certify stages, the audit).

The pipeline knows nothing about terminals: it calls a *progress callback*
``progress(stage: str, text: str, seconds: float | None)`` -- ``seconds=None`` when a stage
starts, its wall time in seconds when it ends (the certify contract). The display the CLI
passes is :class:`stmpc_verify.cli.progress.Progress`.

:class:`Stages` is the timer the pipeline uses: a context manager per stage that records the
stage's time and calls the callback at the start and the end.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator

__all__ = ["ProgressCallback", "Stages"]

#: The callback signature of the certify pipeline: ``(stage, text, seconds or None)``.
ProgressCallback = Callable[[str, str, "float | None"], None]


class Stages:
    """Times named stages and reports them to a progress callback.

    Parameters
    ----------
    progress : callable, optional
        ``progress(stage, text, seconds)``; ``None``: silent.
    """

    def __init__(self, progress: ProgressCallback | None = None) -> None:
        self.progress = progress
        self.timings: dict[str, float] = {}

    @contextlib.contextmanager
    def stage(self, name: str, text: str) -> Iterator[None]:
        """Run one stage: callback at the start, timing recorded and reported at the end
        (also when the stage raises: its text then ends in ``-- FAILED``)."""
        if self.progress is not None:
            self.progress(name, text, None)
        tic = time.perf_counter()
        failed = True
        try:
            yield
            failed = False
        finally:
            self.timings[name] = time.perf_counter() - tic
            if self.progress is not None:
                self.progress(name, f"{text} -- FAILED" if failed else text,
                              self.timings[name])
