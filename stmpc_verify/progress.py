"""Progress display of long work (certify stages, the audit) on stderr.

The pipeline knows nothing about terminals: it calls a *progress callback*
``progress(stage: str, text: str, seconds: float | None)`` -- ``seconds=None`` when a stage
starts, its wall time in seconds when it ends (the certify contract). :class:`Progress` is the
callback the CLI passes:

* ``"rich"``  -- stderr is a terminal: a rich spinner while a stage runs, one line when it ends;
* ``"plain"`` -- stderr is not a terminal (a log, CI, a pipe): one plain line per finished
  stage with its time, flushed at once, e.g. ``[certify] lipschitz      3.2 s  l2, L_P, mu``;
* ``"quiet"`` -- nothing (``--quiet``).

:class:`Stages` is the timer the pipeline uses: a context manager per stage that records the
stage's time and calls the callback at the start and the end.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, Literal, TextIO

__all__ = ["ProgressCallback", "Progress", "Stages", "progress_for"]

#: The callback signature of the certify pipeline: ``(stage, text, seconds or None)``.
ProgressCallback = Callable[[str, str, "float | None"], None]

Mode = Literal["auto", "rich", "plain", "quiet"]


class Progress:
    """A progress callback writing to stderr (see the module docstring for the modes).

    Parameters
    ----------
    mode : {"auto", "rich", "plain", "quiet"}
        ``"auto"``: rich when ``stream`` is a terminal, else plain.
    stream : file, optional
        Where to write (default ``sys.stderr`` at call time).
    prefix : str
        Label of the plain lines (the subcommand).
    """

    def __init__(self, mode: Mode = "auto", stream: TextIO | None = None,
                 prefix: str = "stmpc-verify") -> None:
        self._stream = stream
        self.prefix = prefix
        if mode == "auto":
            mode = "rich" if self.stream.isatty() else "plain"
        self.mode = mode
        self._status: Any = None
        self._console: Any = None
        if mode == "rich":
            from rich.console import Console

            self._console = Console(file=self.stream)

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def __call__(self, stage: str, text: str, seconds: float | None = None) -> None:
        """Report that ``stage`` starts (``seconds=None``) or ended after ``seconds``."""
        if self.mode == "quiet":
            return
        if self.mode == "plain":
            if seconds is not None:
                print(f"[{self.prefix}] {stage:<13} {seconds:7.1f} s  {text}",
                      file=self.stream, flush=True)
            return
        from rich.markup import escape

        if seconds is None:
            self._stop()
            self._status = self._console.status(f"[bold]{escape(stage)}[/]: {escape(text)}",
                                                spinner="dots")
            self._status.start()
        else:
            self._stop()
            self._console.print(f"  [green]done[/] {escape(stage):<13} {seconds:6.1f} s  "
                                f"{escape(text)}", highlight=False)

    def message(self, text: str) -> None:
        """One free-text line (e.g. an audit case's verdict), unless quiet."""
        if self.mode == "quiet":
            return
        self._stop()
        print(text, file=self.stream, flush=True)

    def _stop(self) -> None:
        if self._status is not None:
            self._status.stop()
            self._status = None

    def close(self) -> None:
        """Stop a running spinner (call when the work ends or fails)."""
        self._stop()


def progress_for(quiet: bool, prefix: str = "stmpc-verify") -> Progress:
    """The CLI's progress callback: quiet with ``--quiet``, else rich/plain by terminal."""
    return Progress("quiet" if quiet else "auto", prefix=prefix)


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
