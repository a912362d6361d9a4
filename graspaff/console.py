"""Terminal output for people: log level, progress bars and tables.

``rich`` draws them when it is installed (it comes with the ``[compiler]`` and ``[tui]``
extras) and the stream is a terminal; otherwise output is plain text, so a runtime-only
install and every pipe, log file and test see plain lines. Progress is shown on a terminal
only, and never with ``--quiet``. Standard library at import time; ``rich`` is imported
lazily, and only when it will draw.
"""

from __future__ import annotations

import logging
import sys
from contextlib import contextmanager
from typing import Callable, Iterator, Sequence

__all__ = ["LOG_LEVELS", "print_table", "progress", "setup_logging", "stage_progress",
           "use_rich"]

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def use_rich(stream) -> bool:
    """True when ``stream`` is a terminal and rich is installed."""
    try:
        if not stream.isatty():
            return False
    except (AttributeError, ValueError):
        return False
    import importlib.util
    try:
        return importlib.util.find_spec("rich") is not None
    except (ImportError, ValueError):
        return False


def setup_logging(level: str | None, verbose: int = 0) -> None:
    """The global ``--log-level`` / ``-v`` (``-v`` INFO, ``-vv`` DEBUG; default WARNING)."""
    name = level or ("DEBUG" if verbose >= 2 else "INFO" if verbose == 1 else "WARNING")
    lvl = getattr(logging, name.upper(), logging.WARNING)
    root = logging.getLogger()
    if root.handlers:  # a host (pytest, an embedding program) configured logging already
        root.setLevel(lvl)
        return
    handler: logging.Handler
    if use_rich(sys.stderr):
        from rich.logging import RichHandler
        handler = RichHandler(show_path=False, rich_tracebacks=False)
        fmt = "%(name)s: %(message)s"
    else:
        handler = logging.StreamHandler(sys.stderr)
        fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    root.addHandler(handler)
    root.setLevel(lvl)


Progress = Callable[[str, int, int], None]


@contextmanager
def progress(title: str, *, quiet: bool = False, stream=None) -> Iterator[Progress]:
    """A ``progress(stage, done, total)`` callback: one rich bar per stage on a terminal,
    nothing when ``quiet`` or not a terminal (or rich is missing)."""
    stream = stream or sys.stderr
    if quiet or not use_rich(stream):
        yield lambda stage, done, total: None
        return
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress as Bar, TextColumn,
                               TimeElapsedColumn)
    bar = Bar(TextColumn(f"[bold]{title}[/] {{task.description}}"), BarColumn(),
              MofNCompleteColumn(), TimeElapsedColumn(), console=Console(file=stream),
              transient=False)
    tasks: dict[str, int] = {}

    def update(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=max(int(total), 1))
        bar.update(tasks[stage], completed=int(done), total=max(int(total), 1))

    with bar:
        yield update


@contextmanager
def stage_progress(title: str, stages: int, *, quiet: bool = False, stream=None
                   ) -> Iterator[Callable[[str], None]]:
    """A ``say(message)`` callback drawn as one bar over ``stages`` steps: a message starts
    the next step, an indented message (a step's own progress) only updates the text.
    Nothing drawn when ``quiet`` or not a terminal (or rich is missing); every message is
    also logged at INFO under ``graspaff.TITLE``, so ``-v`` shows the stages in a pipe."""
    stream = stream or sys.stderr
    log = logging.getLogger(f"graspaff.{title}")
    if quiet or not use_rich(stream):
        yield lambda message: log.info("%s", message.strip())
        return
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress as Bar, SpinnerColumn,
                               TextColumn, TimeElapsedColumn)
    bar = Bar(SpinnerColumn(), TextColumn(f"[bold]{title}[/]"), BarColumn(), MofNCompleteColumn(),
              TimeElapsedColumn(), TextColumn("{task.description}"),
              console=Console(file=stream, log_path=False))
    task = bar.add_task("", total=max(int(stages), 1))
    started = [0]

    def say(message: str) -> None:
        log.debug("%s", message.strip())
        if not message.startswith(" "):
            started[0] += 1
            bar.update(task, completed=max(started[0] - 1, 0), description=message)
        else:
            bar.update(task, description=message.strip())

    with bar:
        yield say
        bar.update(task, completed=max(int(stages), 1))


def print_table(headers: Sequence[str], rows: Sequence[Sequence[object]], *, title: str = "",
                stream=None, align: str = "") -> None:
    """Rows under headers: a rich table on a terminal, aligned plain text otherwise.

    ``align`` is one letter per column, ``l`` or ``r`` (default: numbers right)."""
    stream = stream or sys.stdout
    cells = [[("" if c is None else str(c)) for c in r] for r in rows]
    just = [align[k] if k < len(align) else
            ("r" if rows and isinstance(rows[0][k], (int, float)) else "l")
            for k in range(len(headers))]
    if use_rich(stream):
        from rich.console import Console
        from rich.table import Table
        t = Table(title=title or None, title_justify="left")
        for h, j in zip(headers, just):
            t.add_column(h, justify="right" if j == "r" else "left")
        for r in cells:
            t.add_row(*r)
        Console(file=stream).print(t)
        return
    widths = [max([len(h)] + [len(r[k]) for r in cells]) for k, h in enumerate(headers)]

    def line(vals):
        return "  ".join(v.rjust(w) if j == "r" else v.ljust(w)
                         for v, w, j in zip(vals, widths, just)).rstrip()
    if title:
        print(title, file=stream)
    print(line(list(headers)), file=stream)
    for r in cells:
        print(line(r), file=stream)
