"""``graspaff store`` — import a trial CSV into a store, export it, or summarise it."""

from __future__ import annotations

import argparse
from collections import Counter


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="store_command", metavar="ACTION", required=True)
    imp = sub.add_parser("import", help="validate a trial CSV and add it to a store (all or nothing)",
                         description="Validate a trial CSV, then add it to a store in one transaction. "
                                     "Idempotent by trial id: trials already in the store are "
                                     "counted and skipped.",
                         epilog="example:\n  graspaff store import trials.csv --store trials.sqlite",
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    imp.add_argument("csv", help="trial CSV to import (header row, one column per schema variable)")
    imp.add_argument("--store", required=True, help="store: a SQLite file (created if missing) or a postgresql:// URL")
    imp.add_argument("--schema", help="schema TOML (default: the store's, else the bundled grasp schema)")
    imp.add_argument("--new-ids", action="store_true",
                     help="add every trial under a new id (no duplicate check); default: keep the "
                          "CSV's trial ids and skip those already present")
    imp.add_argument("--keep-ids", action="store_true",
                     help="keep the CSV's trial ids (the default; kept for old scripts)")
    exp = sub.add_parser("export", help="write the store's effective trials as CSV (atomically)",
                         epilog="example:\n  graspaff store export copy.csv --store trials.sqlite",
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    exp.add_argument("csv", help="CSV file to write; its folder must exist")
    exp.add_argument("--store", required=True, help="store to read: a SQLite file or a postgresql:// URL")
    exp.add_argument("--all", action="store_true", help="include retracted trials")
    exp.add_argument("--names", action="store_true", help="state names instead of codes")
    info = sub.add_parser("info", help="summarise a store or a trial CSV",
                          epilog="example:\n  graspaff store info trials.sqlite",
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    info.add_argument("path", help="a .sqlite store, a postgresql:// URL or a trial .csv")
    info.add_argument("--schema", help="schema TOML for a CSV (default: bundled grasp schema)")


def run(args: argparse.Namespace) -> int:
    import sys

    from graspaff.sources import resolve_schema
    from graspaff.store import TrialStore
    if args.store_command == "import":
        schema = resolve_schema(args.schema, args.store)
        from graspaff.trials import catalog_warnings, read_trials_csv
        trials = read_trials_csv(args.csv, schema)  # validate fully before touching the store
        for w in catalog_warnings(trials, schema):
            print(f"graspaff store import: warning: {args.csv}: {w}", file=sys.stderr)
        with TrialStore(args.store, schema) as store:
            res = store.import_trials(trials, new_ids=args.new_ids)
            c = store.count()
            where = store.path  # a URL is shown without its password
        print(f"imported {args.csv}: {res}; {where} now holds {c['effective']} "
              f"effective trials")
        return 0
    if args.store_command == "export":
        with TrialStore.open(args.store, read_only=True) as store:
            n = store.export_csv(args.csv, include_retracted=args.all, names=args.names)
        print(f"exported {n} trials to {args.csv}")
        return 0
    from graspaff.console import print_table
    head, headers, rows = summary_parts(args.path, args.schema)
    print("\n".join(head))
    print_table(headers, rows)
    return 0


def summary(path: str, schema_path: str | None = None) -> str:
    """A few lines on a store or CSV: counts per object and per goal outcome."""
    head, headers, rows = summary_parts(path, schema_path)
    width = max([len(r[0]) for r in rows] + [6])
    lines = list(head)
    lines.append(f"{'object':<{width}}  trials  " + "  ".join(f"{h:>8}" for h in headers[2:]))
    for r in rows:
        lines.append(f"{r[0]:<{width}}  {r[1]:>6}  " + "  ".join(f"{c:>8}" for c in r[2:]))
    return "\n".join(lines)


def summary_parts(path: str, schema_path: str | None = None):
    """``(head lines, table headers, table rows)`` of :func:`summary`."""
    from graspaff.schema import default_schema, load_schema
    from graspaff.sources import is_store
    if is_store(path):
        from graspaff.store import TrialStore
        with TrialStore.open(path, read_only=True) as store:
            schema, trials, counts = store.schema, store.effective_trials(), store.count()
            path = str(store.path)  # a URL without its password
        head = (f"{path}: store, schema {schema.name!r}, {counts['trials']} trial rows, "
                f"{counts['retracted']} retracted, {counts['effective']} effective")
    else:
        from graspaff.trials import read_trials_csv
        schema = load_schema(schema_path) if schema_path else default_schema()
        trials = read_trials_csv(path, schema)
        head = f"{path}: trial CSV, schema {schema.name!r}, {len(trials)} trials"
    g = schema.goal_index
    gv = schema.variables[g]
    named = {t.object for t in trials if t.object}
    unnamed = sum(1 for t in trials if not t.object)
    outcome = Counter(gv.states[t.codes[g]].name for t in trials)
    # "(unnamed)" is a row of the table (trials without an object name), not an object
    objects = f"objects: {len(named)}" + (f" (and {unnamed} trials without an object name)"
                                          if unnamed else "")
    lines = [head, f"{objects}; actions: {schema.n_actions()}",
             f"{gv.name}: " + ", ".join(f"{s.name} {outcome.get(s.name, 0)}" for s in gv.states)]
    by_obj: dict[str, Counter] = {}
    for t in trials:
        by_obj.setdefault(t.object or "(unnamed)", Counter())[t.codes[g]] += 1
    headers = ["object", "trials", *(s.name for s in gv.states)]
    rows = [[o, sum(c.values()), *(c.get(k, 0) for k in range(gv.card))]
            for o, c in sorted(by_obj.items())]
    return lines, headers, rows
