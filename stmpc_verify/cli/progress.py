"""Progress on stderr for the CLI layer: one display for every subcommand.

* :class:`Progress` -- the stage callback of ``certify``, ``certify-audit`` and ``levers``
  (the contract: :mod:`stmpc_verify.core.stages`):

  * ``"rich"``  -- stderr is a terminal: a rich spinner while a stage runs, one line when it ends;
  * ``"plain"`` -- stderr is not a terminal (a log, CI, a pipe): one plain line per finished
    stage with its time, flushed at once, e.g. ``[certify] lipschitz      3.2 s  l2, L_P, mu``;
  * ``"quiet"`` -- nothing (``--quiet``);

* :class:`TaskBars` -- counted work (plant steps of each controller run, trials of ``tune``):
  rich bars on a terminal, plain lines otherwise, nothing with ``--quiet``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, Literal, TextIO

__all__ = ["Progress", "TaskBars", "progress_for"]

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


#: ``plain(name, done, total, info, seconds)`` -> the plain line to print, or ``None``.
PlainLine = Callable[[str, int, int, str, float], "str | None"]


class TaskBars:
    """Counted work on stderr: one rich bar per task on a terminal; otherwise the line that
    ``plain`` makes of each update (``None``: nothing); nothing at all when ``quiet``.

    Parameters
    ----------
    quiet : bool
        ``--quiet``: no output.
    plain : callable
        ``plain(name, done, total, info, seconds)`` -- ``seconds`` since the task's first
        update -- returns the plain line for an update, or ``None``.
    columns : callable, optional
        ``columns()`` -> the rich columns of the bars (default: rich's).
    every : int
        On a terminal, redraw a task only every ``every`` updates (and at its end).
    """

    def __init__(self, quiet: bool, plain: PlainLine,
                 columns: Callable[[], tuple] | None = None, every: int = 1) -> None:
        self.quiet, self.plain, self.every = quiet, plain, max(1, int(every))
        self.bar: Any = None
        self.tasks: dict[str, Any] = {}
        self.started: dict[str, float] = {}
        if not quiet and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import Progress as RichProgress

            self.bar = RichProgress(*(columns() if columns else ()),
                                    console=Console(stderr=True), transient=True)

    def __enter__(self) -> TaskBars:
        if self.bar is not None:
            self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)  # type: ignore[arg-type]

    def update(self, name: str, done: int, total: int, info: str = "") -> None:
        """Task ``name`` has ``done`` of ``total`` units finished."""
        if self.quiet:
            return
        now = time.perf_counter()
        self.started.setdefault(name, now)
        if self.bar is None:
            line = self.plain(name, done, total, info, now - self.started[name])
            if line is not None:
                print(line, file=sys.stderr, flush=True)
            return
        if done % self.every and done != total:
            return
        if name not in self.tasks:
            self.tasks[name] = self.bar.add_task(name, total=total, info=info)
        self.bar.update(self.tasks[name], completed=done, info=info)
