"""Run ``graspaff ARGS`` with the label path stamped: ``tui_trace.py TRACE_FILE ARGS...``.

Used by ``tests/bench/tui/bench_tui_label.py --tmux --trace`` to find where key→recorded goes. One line per
stamp, ``name monotonic-seconds [detail]``, written as it happens (the TUI is killed at the
end, so nothing waits for exit). The clock is CLOCK_MONOTONIC, the same as the benchmark's
``perf_counter`` in another process, so the stamps line up with its send and receive times:

* ``key``: the key event's own time (Textual stamps it in its input thread, when it is parsed)
  and ``keyq``: when the app's handler got it (after the event queue);
* ``act0`` / ``act1``: the label action (guard, write, status line, panel) starts / returns;
* ``tx0`` / ``tx1``: the store's write transaction (ends after the commit) starts / returns;
* ``disp0`` / ``disp1``: the app hands a frame to the driver (after the compositor rendered
  it) — ``disp1 ... R`` marks the frame holding "recorded #";
* ``out``: the output thread has written and flushed a chunk holding "recorded #";
* ``painted``: the screen was told a frame with its panel was drawn (the guard's window
  opens here when the trial is new): key→``painted`` is when the next trial is on screen.
Nothing here changes what the program does; it only wraps methods.
"""

from __future__ import annotations

import sys
import time

now = time.monotonic
_out = open(sys.argv[1], "a", buffering=1)


def log(name: str, t: float, detail: str = "") -> None:
    _out.write(f"{name} {t:.6f} {detail}\n")


def wrap(cls, name: str, before: str, after: str) -> None:
    real = getattr(cls, name)

    def wrapped(*a, **kw):
        log(before, now())
        try:
            return real(*a, **kw)
        finally:
            log(after, now())
    setattr(cls, name, wrapped)


def install() -> None:
    from textual import events
    from textual.app import App
    from textual.drivers import _writer_thread

    from graspaff.store import TrialStore
    from graspaff.tui.app import GraspaffApp
    from graspaff.tui.view.label import LabelScreen

    real_on_event = GraspaffApp.on_event

    async def on_event(self, event):
        if isinstance(event, events.Key):
            log("key", event.time, event.key)
            log("keyq", now(), event.key)
        return await real_on_event(self, event)
    GraspaffApp.on_event = on_event
    wrap(LabelScreen, "label_key", "act0", "act1")
    wrap(TrialStore, "record_label", "tx0", "tx1")
    real_painted = getattr(LabelScreen, "_painted", None)  # (not in code before the guard)

    def painted(self, gen):
        log("painted", now())
        return real_painted(self, gen)
    if real_painted is not None:
        LabelScreen._painted = painted

    real_display = App._display

    def display(self, screen, renderable):
        log("disp0", now())
        real_display(self, screen, renderable)
        mark = ""
        try:
            status = self.screen.query_one("#status")
            mark = "R" if "recorded #" in str(status.content) else ""
        except Exception:  # noqa: BLE001 — another screen: no status line
            pass
        log("disp1", now(), mark)
    App._display = display

    real_run = _writer_thread.WriterThread.run

    def run(self):
        file = self._file

        class Stamped:
            # The output thread's file: a write holding "recorded #" is stamped once flushed.
            def __init__(self):
                self.pending = False

            def write(self, text):
                self.pending |= "recorded #" in text
                return file.write(text)

            def flush(self):
                file.flush()
                if self.pending:
                    log("out", now())
                    self.pending = False

            def __getattr__(self, name):
                return getattr(file, name)
        self._file = Stamped()
        real_run(self)
    _writer_thread.WriterThread.run = run


if __name__ == "__main__":
    install()
    from graspaff.cli import main
    sys.exit(main(sys.argv[2:]))
