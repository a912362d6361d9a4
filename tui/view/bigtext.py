"""Block letters for the trial banner on large terminals (readable from a metre away).

A 5-row font of ``█`` cells: lower-case letters are drawn as capitals, digits and a few
signs are included, anything else is a blank cell. :func:`render` returns the rows, or
``None`` when the text does not fit the width (the caller then uses ordinary bold text).
"""

from __future__ import annotations

__all__ = ["HEIGHT", "render", "width"]

HEIGHT = 5

# Each glyph: 5 rows, '#' = filled. Widths vary (3 or 5 columns).
_GLYPHS = {
    "a": (".#.", "#.#", "###", "#.#", "#.#"), "b": ("##.", "#.#", "##.", "#.#", "##."),
    "c": (".##", "#..", "#..", "#..", ".##"), "d": ("##.", "#.#", "#.#", "#.#", "##."),
    "e": ("###", "#..", "##.", "#..", "###"), "f": ("###", "#..", "##.", "#..", "#.."),
    "g": (".##", "#..", "#.#", "#.#", ".##"), "h": ("#.#", "#.#", "###", "#.#", "#.#"),
    "i": ("###", ".#.", ".#.", ".#.", "###"), "j": ("..#", "..#", "..#", "#.#", ".#."),
    "k": ("#.#", "#.#", "##.", "#.#", "#.#"), "l": ("#..", "#..", "#..", "#..", "###"),
    "m": ("#...#", "##.##", "#.#.#", "#...#", "#...#"), "n": ("#..#", "##.#", "#.##", "#..#", "#..#"),
    "o": (".#.", "#.#", "#.#", "#.#", ".#."), "p": ("##.", "#.#", "##.", "#..", "#.."),
    "q": (".#.", "#.#", "#.#", "##.", ".##"), "r": ("##.", "#.#", "##.", "#.#", "#.#"),
    "s": (".##", "#..", ".#.", "..#", "##."), "t": ("###", ".#.", ".#.", ".#.", ".#."),
    "u": ("#.#", "#.#", "#.#", "#.#", "###"), "v": ("#.#", "#.#", "#.#", "#.#", ".#."),
    "w": ("#...#", "#...#", "#.#.#", "##.##", "#...#"), "x": ("#.#", "#.#", ".#.", "#.#", "#.#"),
    "y": ("#.#", "#.#", ".#.", ".#.", ".#."), "z": ("###", "..#", ".#.", "#..", "###"),
    "0": ("###", "#.#", "#.#", "#.#", "###"), "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("##.", "..#", ".#.", "#..", "###"), "3": ("##.", "..#", ".#.", "..#", "##."),
    "4": ("#.#", "#.#", "###", "..#", "..#"), "5": ("###", "#..", "##.", "..#", "##."),
    "6": (".##", "#..", "###", "#.#", "###"), "7": ("###", "..#", ".#.", ".#.", ".#."),
    "8": ("###", "#.#", "###", "#.#", "###"), "9": ("###", "#.#", "###", "..#", "##."),
    "-": ("...", "...", "###", "...", "..."), "/": ("..#", "..#", ".#.", "#..", "#.."),
    ".": (".", ".", ".", ".", "#"), "#": (".#.#.", "#####", ".#.#.", "#####", ".#.#."),
    " ": ("..", "..", "..", "..", ".."), "·": ("..", "..", ".#", "..", ".."),
}
_BLANK = ("...", "...", "...", "...", "...")


def _glyph(ch: str) -> tuple[str, ...]:
    return _GLYPHS.get(ch.lower(), _BLANK)


def width(text: str) -> int:
    """Columns :func:`render` needs for ``text`` (one blank column between glyphs)."""
    return sum(len(_glyph(c)[0]) + 1 for c in text) - (1 if text else 0)


def render(text: str, max_width: int) -> list[str] | None:
    """``text`` as :data:`HEIGHT` rows of block letters, or ``None`` if wider than ``max_width``."""
    if not text or width(text) > max_width:
        return None
    rows = []
    for r in range(HEIGHT):
        rows.append(" ".join(_glyph(c)[r] for c in text).replace("#", "█").replace(".", " "))
    return rows
