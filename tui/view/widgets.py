"""Widgets of the labelling screen. They only show what the session hands them.

Each widget has one ``show(...)`` method the screen calls with plain data; none of them
touches the store, so what is on screen is exactly what the session returned.
"""

from __future__ import annotations

from rich.cells import cell_len
from rich.text import Text
from textual.widgets import DataTable, Static

from graspaff.tui.view import bigtext
from graspaff.tui.session import Prediction, Recorded, Session, TrialSpec
from graspaff.runtime.commands.humane import misfit_line

__all__ = ["CountMatrix", "InfoLine", "LatestLabels", "ProgressLine", "StatusLine",
           "TrialPanel"]

_SOURCE = {"plan": "plan", "suggest": "suggestion", "robot": "robot", "undo": "undone",
           "redo": "redone"}

#: The banner uses block letters from this terminal height on (rows left for the rest).
BIG_FROM_HEIGHT = 40


def bar(done: int, planned: int, width: int = 20) -> str:
    """A text progress bar ``█████░░░``."""
    full = 0 if planned == 0 else round(width * done / planned)
    return "█" * full + "░" * (width - full)


def trial_number(session: Session, spec: TrialSpec) -> str:
    """``item 5/16`` for a plan item, ``off plan`` otherwise."""
    if spec.plan_item is not None and session.plan.has_item(spec.plan_item):
        return f"item {session.plan.item(spec.plan_item).position + 1}/{len(session.plan.items)}"
    return "off plan"


class TrialPanel(Static):
    """The trial to run now: a banner (object, action, number; block letters on a large
    terminal), the features, the action in words, the table's prediction, why this trial.

    While the trial is one the operator has not seen yet (:attr:`fresh`, set and cleared by
    the screen), the banner says ``◀ NEW TRIAL``, fields that differ from the previous trial
    are marked ``◀ changed`` and the border is highlighted (class ``-changed``). In blind mode
    nothing on the panel shows past outcomes of the trial (nor the table's prediction)."""

    DEFAULT_CSS = """
    TrialPanel { border: round $accent; padding: 0 1; height: auto; }
    TrialPanel.-changed { border: heavy $warning; }
    """

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self._previous: TrialSpec | None = None
        self._shown: TrialSpec | None = None
        self.fresh = False
        #: ``show`` gave it content that no frame has rendered yet (the guard's window must
        #: not open before the frame with the trial is drawn: see ``LabelScreen._painted``).
        self.unrendered = False

    def update(self, *args, **kw) -> None:
        self.unrendered = True
        super().update(*args, **kw)

    def render_lines(self, crop):
        # Called by the compositor while it renders a frame, which goes to the terminal
        # in the same step.
        self.unrendered = False
        return super().render_lines(crop)

    def _banner(self, session: Session, spec: TrialSpec, t: Text, changed: set[str]) -> None:
        words = [spec.object or "?"] + [w for _, w in session.action_words(spec.action, short=True)]
        head = Text(f" TRIAL {trial_number(session, spec)} ", style="bold reverse")
        head.append(f"  {' · '.join(words)}", style="bold")
        if changed:
            head.append("   ◀ NEW TRIAL", style="bold reverse yellow")
        t.append_text(head)
        t.append("\n")
        if self.app.size.height < BIG_FROM_HEIGHT:
            return
        # Block letters, as many words per line as fit; a changed word in yellow.
        width = max(20, self.app.size.width - 6)
        lines: list[list[str]] = [[]]
        for w in words:
            if lines[-1] and bigtext.width("   ".join(lines[-1] + [w])) > width:
                lines.append([])
            lines[-1].append(w)
        for line in lines:
            blocks = [bigtext.render(w, width) for w in line]
            if not all(blocks):
                return  # a word wider than the terminal: the plain banner must do
            for r in range(bigtext.HEIGHT):
                for k, (w, b) in enumerate(zip(line, blocks)):
                    t.append(("   " if k else "") + b[r],
                             style="bold yellow" if w in changed else "bold")
                t.append("\n")

    def show(self, session: Session, spec: TrialSpec | None, pred: Prediction | None) -> None:
        if spec is None:
            self.border_title = "Trial"
            idle = session.idle_text()   # complete, or a station waiting for its database
            self.update(Text(idle, style="bold green" if idle.startswith("The plan is complete")
                             else "bold yellow"))
            return
        if self._shown is None or self._shown.key != spec.key:
            self._previous, self._shown = self._shown, spec
        prev = self._previous
        self.border_title = f"Trial — {_SOURCE.get(spec.source, spec.source)}"
        changed: set[str] = set()
        prev_words: dict[str, str] = {}
        if prev is not None and prev.key != spec.key:
            prev_words = dict(session.action_words(prev.action))
            if prev.object != spec.object:
                changed.add(spec.object)
            for (var, label), (_, short) in zip(session.action_words(spec.action),
                                                session.action_words(spec.action, short=True)):
                if prev_words.get(var) != label:
                    changed.add(short)
        t = Text()
        if not self.fresh:
            changed, prev_words = set(), {}
        self._banner(session, spec, t, changed if prev is not None else set())
        feats = " · ".join(label for _, label in session.feature_words(spec.features))
        t.append(f"{'object':<8} ", style="dim")
        t.append(spec.object or "(unnamed)", style="bold")
        t.append(f"  {feats}")
        t.append("  ◀ changed\n" if self.fresh and prev is not None and prev.object != spec.object
                 else "\n",
                 style="bold yellow")
        for var, text in session.measured_words(spec):   # measured features: the numbers
            t.append(f"{var:<8} ", style="dim")
            t.append(f"{text}\n", style="green")
        for var, label in session.action_words(spec.action):
            t.append(f"{var:<8} ", style="dim")
            t.append(label, style="bold cyan")
            t.append("  ◀ changed\n" if prev_words and prev_words.get(var) != label else "\n",
                     style="bold yellow")
        t.append(f"{'table':<8} ", style="dim")
        if session.blind and pred is not None:
            t.append("hidden (blind mode): shown once the label is recorded\n", style="italic")
        elif pred is None:
            t.append("no prediction (no table loaded)\n", style="italic")
        else:
            best = max(range(len(pred.probs)), key=lambda k: pred.probs[k])
            for k, (s, p) in enumerate(zip(session.goal.states, pred.probs)):
                t.append(f"{s.name} {p:.2f}", style="bold" if k == best else "")
                if pred.interval is not None and k == pred.state:
                    # the credible interval: 0.70 from 3 trials and from 300 look different
                    t.append(f" [{pred.interval[0]:.2f}–{pred.interval[1]:.2f}]", style="dim")
                t.append("  ")
            t.append(f"support {pred.support}" + (" (novel)" if pred.novel else "") + "\n",
                     style="dim")
            if pred.misfit:
                t.append(f"{'':<9}{misfit_line()}\n", style="bold red")
        seen = session.outcome_counts(spec.object, spec.action)
        t.append(f"{'so far':<8} ", style="dim")
        if session.blind:  # the number of labels, never their outcomes
            t.append(f"{sum(seen)} label(s) (outcomes hidden: blind mode)\n" if sum(seen)
                     else "no labels yet\n")
        else:
            t.append((", ".join(f"{s.name} {n}" for s, n in zip(session.goal.states, seen) if n)
                      or "no labels yet") + "\n")
        t.append(f"{'why':<8} ", style="dim")
        t.append("the trial expected to teach the model most (why: hidden in blind mode)"
                 if session.blind and spec.source == "suggest" else spec.reason)
        left = session.left_unlabelled[-1] if session.left_unlabelled else None
        if left is not None and left.by_key == spec.key:
            t.append(f"\n{'before':<8} ", style="dim")
            t.append(f"⚠ {left.text} was left UNLABELLED (the robot announced this one)",
                     style="bold yellow")
        if session.pending_note:
            t.append(f"\n{'note':<8} ", style="dim")
            t.append(session.pending_note, style="italic yellow")
        self.update(t)


class StatusLine(Static):
    """The last thing that happened ("recorded #id", undo, skip, errors) and, below it, a
    key that was not recorded — so an ignored key never hides the last recorded label."""

    DEFAULT_CSS = """
    StatusLine { height: auto; padding: 0 1; }
    StatusLine.-warning { background: $warning 30%; }
    StatusLine.-error { background: $error 40%; }
    """

    def on_mount(self) -> None:
        self._main: Text = Text(str(self.content))
        self._extra: Text | None = None
        self._rows = -1  # lines last drawn (-1: unknown or wrapped: lay out again)

    def _draw(self) -> None:
        t = self._main.copy()
        if self._extra is not None:
            t.append("\n")
            t.append_text(self._extra)
        # A layout pass only when the line count (the height) may change: "recorded #id"
        # after "recorded #id" is a repaint of this widget alone (key→recorded).
        rows = t.plain.count("\n") + 1
        width = self.content_region.width
        fits = width > 0 and all(cell_len(line) <= width for line in t.plain.split("\n"))
        self.update(t, layout=not (fits and rows == self._rows))
        self._rows = rows if fits else -1

    def recorded(self, session: Session, rec: Recorded) -> None:
        t = Text()
        t.append(f"recorded #{rec.trial_id}" if rec.trial_id > 0 else
                 f"journaled j{-rec.trial_id} (the database is away: uploaded when back)",
                 style="bold green")
        t.append(f" {session.goal.states[rec.state].name} — {rec.object} · "
                 f"{session.action_text(rec.action)}")
        if rec.redo_of is not None:
            t.append(f" (redo of #{rec.redo_of})")
        if rec.note:
            t.append(f" · note: {rec.note}", style="italic")
        if session.blind and rec.prediction is not None:
            t.append(" · the table said " + " ".join(
                f"{s.name} {p:.2f}" for s, p in zip(session.goal.states, rec.prediction.probs)),
                style="dim")
        if rec.warning:
            t.append(f"\n⚠ #{rec.trial_id} {rec.warning}", style="bold")
        self.set_class(bool(rec.warning), "-warning")
        self.remove_class("-error")
        self._main, self._extra = t, None
        self._draw()

    def say(self, text: str, kind: str = "") -> None:
        self.set_class(kind == "warning", "-warning")
        self.set_class(kind == "error", "-error")
        self._main, self._extra = Text(text), None
        self._draw()

    def also(self, text: str, style: str = "bold") -> None:
        """A second line under the last message (an ignored key, a dropped note)."""
        self._extra = Text(text, style=style)
        self._draw()


class ProgressLine(Static):
    """Plan progress, overall and for the current object; the mode; a rebuild in progress."""

    DEFAULT_CSS = "ProgressLine { height: 1; padding: 0 1; color: $text-muted; }"

    def show(self, session: Session, rebuild: str = "") -> None:
        p = session.progress
        obj = session.current.object if session.current else ""
        line = f"plan {p.done}/{p.planned} {bar(p.done, p.planned, 16)}"
        if obj in p.per_object:
            d, n = p.per_object[obj]
            line += f"  {obj} {d}/{n}"
        line += f"  mode: {session.mode}" + (" (blind)" if session.blind else "")
        if rebuild:
            line += f"  │ {rebuild}"
        self.update(line)


class InfoLine(Static):
    """Who is labelling (a warning when it is only the login name) and the labels by outcome."""

    DEFAULT_CSS = """
    InfoLine { height: 1; padding: 0 1; }
    """

    def show(self, session: Session, operator_note: str = "", store_writer: str = "") -> None:
        t = Text()
        t.append("operator ", style="dim")
        t.append(session.operator or "(none)", style="bold")
        if operator_note:
            t.append(f" ⚠ {operator_note}", style="bold yellow")
        if store_writer:  # the store's writer (a lease), when the app is told one
            t.append(f"  {store_writer}", style="bold")
        t.append("  labels ", style="dim")
        totals = session.outcome_totals()
        t.append(f"{sum(totals)} (blind)" if session.blind else
                 " ".join(f"{s.name} {n}" for s, n in zip(session.goal.states, totals)))
        if session.left_unlabelled:
            t.append(f"  ⚠ {len(session.left_unlabelled)} left unlabelled", style="bold yellow")
        self.update(t)


class LatestLabels(Static):
    """The newest effective labels, newest first, ⚠ on those that contradicted the table
    (the mark is stored, so it lasts). Plain text in columns rather than a DataTable: it is
    redrawn after every label and must cost little; it takes no focus, keys go to the screen."""

    DEFAULT_CSS = "LatestLabels { height: 1fr; border: round $primary; padding: 0 1; }"

    def on_mount(self) -> None:
        self.border_title = "Latest labels"

    def on_resize(self, event) -> None:
        # As many labels as the rows give (a large terminal shows more, not empty rows).
        rows = max(1, self.size.height - 1)
        session = getattr(self.screen, "session", None)
        if session is not None and rows != session.n_latest:
            session.n_latest = rows
            session.refresh_latest()
            self.show(session)

    def show(self, session: Session) -> None:
        cur = session.current
        # Blind mode: the outcome of a row of the trial on screen is not shown.
        hide = (lambda r: session.blind and cur is not None
                and (r.object, r.action) == (cur.object, cur.action))
        rows = [(str(r.trial_id), r.object, session.action_text(r.action),
                 "(blind)" if hide(r) else session.goal.states[r.state].name,
                 "⚠" if r.warning else "", r.note[:24])
                for r in session.latest]
        head = ("#", "object", "action", "label", "⚠", "note")
        widths = [max([len(h)] + [len(r[k]) for r in rows]) for k, h in enumerate(head)]
        t = Text()
        t.append("  ".join(h.ljust(w) for h, w in zip(head, widths)).rstrip(), style="bold")
        for r in rows:
            t.append("\n")
            line = "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
            t.append(line, style="bold yellow" if r[4] else "")
        self.update(t)


class CountMatrix(DataTable):
    """Object × action counts of effective labels split by outcome (``3/1/0`` in state
    order, ``·`` for none), with the plan's done / planned. Blind mode: the number of labels
    per cell only, never their outcomes."""

    def show(self, session: Session) -> None:
        self.clear(columns=True)
        n = session.schema.n_actions()
        self.add_column("object")
        for a in range(n):
            self.add_column(f"A{a + 1}")
        self.add_column("plan")
        objs, matrix = session.outcome_matrix()
        prog = session.progress.per_object
        for o, row in zip(objs, matrix):
            d, p = prog.get(o, (0, 0))
            cells = [(str(sum(c)) if session.blind else "/".join(map(str, c))) if sum(c) else "·"
                     for c in row]
            self.add_row(o, *cells,
                         f"{d}/{p}" if p else "")
