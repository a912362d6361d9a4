"""Every numeric option of every command is range-checked at parse time: each takes one of
:mod:`graspaff.argtypes`' types (never a bare ``int``/``float``/lambda), and every value
just outside its range, a word, ``nan`` — each is one line on stderr naming the option,
exit 2, no traceback (``client --count -5`` was an IndexError, ``--pipeline 300``
accepted although the help said 1..255, ``learn --max-parents 0`` accepted silently,
``dbc --base-id banana`` "invalid <lambda> value")."""

from __future__ import annotations

import argparse

import pytest

from graspaff.argtypes import CAN_BASE_ID, Number, Whole
from graspaff.cli import _parser, main

_NOT_NUMERIC = {str.upper}     # --log-level: a choice, upper-cased


def _walk():
    """``(command words, option, type)`` for every typed option of every (sub)command."""
    parser, _ = _parser()
    todo = [([name], sp) for name, sp in parser.subparsers.items()]
    while todo:
        words, sp = todo.pop()
        for a in sp._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo += [([*words, n], s) for n, s in a.choices.items()]
            elif a.type is not None and a.option_strings:
                yield words, a.option_strings[-1], a.type


_OPTIONS = sorted(_walk(), key=lambda t: (t[0], t[1]))
_CASES = [(w, opt, v) for w, opt, t in _OPTIONS if isinstance(t, (Whole, Number))
          for v in t.outside()]


def test_every_typed_option_uses_a_range_checked_type():
    bare = [(" ".join(w), opt, t) for w, opt, t in _OPTIONS
            if not isinstance(t, (Whole, Number)) and t not in _NOT_NUMERIC]
    assert not bare, f"options with an unchecked type (use graspaff.argtypes): {bare}"
    assert len(_OPTIONS) >= 50      # the walk reached every command's options


@pytest.mark.parametrize("words,opt,value", _CASES,
                         ids=[f"{' '.join(w)} {o} {v}" for w, o, v in _CASES])
def test_out_of_range_is_one_line_and_exit_2(words, opt, value, capsys):
    try:
        rc = main([*words, f"{opt}={value}"])
    except SystemExit as exc:          # argparse's error(): the one-line exit
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2, (words, opt, value, out, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert opt in err and (value in err or repr(value) in err), err


def test_the_issues_own_examples():
    assert Whole(1, 255).outside()[-2:] == ["0", "256"]
    for t, bad in ((Whole(1), "-5"), (Whole(1, 255), "0"), (Whole(1, 255), "300"),
                   (CAN_BASE_ID, "banana"), (CAN_BASE_ID, "0x7F0"), (Number(0, 1), "nan")):
        with pytest.raises(argparse.ArgumentTypeError, match="allowed|outside"):
            t(bad)
    assert CAN_BASE_ID("0x600") == 0x600 and CAN_BASE_ID("1536") == 1536
    assert CAN_BASE_ID("0x7E0") == 0x7E0                   # the last base whose 32 ids fit
    assert Number(0, 1, lo_open=True)("1") == 1.0


@pytest.mark.parametrize("argv", [
    ["client", "--tcp", "127.0.0.1:1", "--count", "-5", "info"],
    ["client", "--tcp", "127.0.0.1:1", "--pipeline", "0", "info"],
    ["client", "--tcp", "127.0.0.1:1", "--pipeline", "300", "info"],
    ["learn", "--max-parents", "0"],
    ["dbc", "--base-id", "banana"],
])
def test_space_separated_values_too(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "<lambda>" not in err, err
