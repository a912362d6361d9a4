"""Compiling the generated C and measuring it: which compilers are here, the warning flags
every build uses, and the flash (text + rodata) and RAM (data + bss) of an object file.

Used by ``graspaff export-c`` to report flash per network and by the tests and the
benchmark to build their harnesses with the same flags. The sizes come from the
toolchain's own ``size -A`` on an object built with ``-ffunction-sections
-fdata-sections``, so every function and array is its own section and nothing is counted
that a linker would not place.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

__all__ = ["ARM_FLAGS", "HOST_FLAGS", "STRICT", "Toolchain", "ToolchainError", "arm", "host",
           "measure_object"]

# The bar: warning-free as C99 with every common warning, pedantic.
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
# Cortex-M4, optimised for size, one section per function and array (what a firmware build
# with --gc-sections keeps); freestanding, as on bare metal: no C library is needed, only
# the compiler's own <stdint.h>.
ARM_FLAGS = STRICT + ("-ffreestanding", "-mcpu=cortex-m4", "-mthumb", "-Os", "-ffunction-sections",
                     "-fdata-sections")
HOST_FLAGS = STRICT + ("-O2",)


class ToolchainError(Exception):
    """A compiler or ``size`` failed; the message carries its output."""


@dataclass(frozen=True)
class Toolchain:
    """A C compiler and its binutils (``size``, ``nm``) by path; ``label`` for reports."""

    cc: str
    size: str
    nm: str
    label: str
    flags: tuple[str, ...]
    mcu: bool = False         # builds for the microcontroller (not this machine)

    def version(self) -> str:
        out = subprocess.run([self.cc, "--version"], capture_output=True, text=True, check=False)
        return (out.stdout.splitlines() or ["?"])[0]

    def compile(self, sources: Sequence[os.PathLike | str], out: os.PathLike | str, *,
                extra: Sequence[str] = (), link: bool = False, include: Sequence[str] = ()) -> Path:
        """Compile ``sources`` to an object (or, with ``link``, a program) at ``out``."""
        cmd = [self.cc, *self.flags, *extra, *(f"-I{i}" for i in include)]
        cmd += ([] if link else ["-c"]) + [str(s) for s in sources] + ["-o", str(out)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0 or res.stderr.strip():
            raise ToolchainError(f"{' '.join(cmd)}\n{res.stdout}{res.stderr}")
        return Path(out)

    def undefined_symbols(self, obj: os.PathLike | str) -> list[str]:
        """Symbols ``obj`` needs from elsewhere (libc, libgcc): none for the generated code."""
        res = subprocess.run([self.nm, "-u", str(obj)], capture_output=True, text=True, check=True)
        return [line.split()[-1] for line in res.stdout.splitlines() if line.strip()]


def _find(*names: str) -> str | None:
    for n in names:
        p = shutil.which(n)
        if p:
            return p
    return None


def arm() -> Toolchain | None:
    """``arm-none-eabi-gcc`` for Cortex-M4 ``-Os``, if installed (Debian: gcc-arm-none-eabi)."""
    cc = _find("arm-none-eabi-gcc")
    size, nm = _find("arm-none-eabi-size"), _find("arm-none-eabi-nm")
    if not (cc and size and nm):
        return None
    return Toolchain(cc, size, nm, "arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -Os", ARM_FLAGS, True)


def host(flags: Sequence[str] = HOST_FLAGS) -> Toolchain | None:
    """This machine's ``gcc`` (or ``cc``), if installed."""
    cc = _find("gcc", "cc")
    size, nm = _find("size"), _find("nm")
    if not (cc and size and nm):
        return None
    return Toolchain(cc, size, nm, f"{Path(cc).name} (host)", tuple(flags))


@dataclass(frozen=True)
class Sizes:
    """Bytes of one object file: ``flash`` = text + rodata, ``ram`` = data + bss."""

    text: int
    rodata: int
    ram: int

    @property
    def flash(self) -> int:
        return self.text + self.rodata


def measure_object(tc: Toolchain, obj: os.PathLike | str) -> Sizes:
    """Section sizes of ``obj`` from ``size -A`` (SysV format: one line per section)."""
    res = subprocess.run([tc.size, "-A", str(obj)], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise ToolchainError(res.stderr.strip() or f"{tc.size} failed on {obj}")
    text = rodata = ram = 0
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        name, n = parts[0], int(parts[1])
        if name.startswith(".text"):
            text += n
        elif name.startswith((".rodata", ".data.rel.ro")):   # the latter: PIE hosts
            rodata += n
        elif name.startswith((".data", ".bss")):
            ram += n
    return Sizes(text, rodata, ram)


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_FRAME = re.compile(r"\\n(\d+) bytes \(([a-z,]+)\)")


def worst_stack(ci_path: os.PathLike | str) -> dict[str, int]:
    """Worst-case stack in bytes of every function of a ``-fcallgraph-info=su`` call graph
    (its own frame plus its deepest callee chain). Raises :class:`ToolchainError` on
    recursion, a dynamically sized frame, or a call to a function outside the graph."""
    text = Path(ci_path).read_text()
    frame: dict[str, int] = {}
    for title, label in _NODE.findall(text):
        m = _FRAME.search(label)
        if m is None:
            raise ToolchainError(f"call to {title}, outside the generated code")
        if m.group(2) != "static":
            raise ToolchainError(f"{title} has a {m.group(2)} stack frame")
        frame[title] = int(m.group(1))
    calls: dict[str, set[str]] = {t: set() for t in frame}
    for src, dst in _EDGE.findall(text):
        calls.setdefault(src, set()).add(dst)
    depth: dict[str, int] = {}
    for root in frame:   # iterative DFS: gray = on the current path (a cycle = recursion)
        if root in depth:
            continue
        stack, gray = [(root, iter(sorted(calls[root])))], {root}
        while stack:
            fn, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                depth[fn] = frame[fn] + max((depth[c] for c in calls[fn]), default=0)
                gray.discard(fn)
                stack.pop()
            elif nxt in gray:
                raise ToolchainError(f"recursion: {fn} calls {nxt}")
            elif nxt not in depth:
                if nxt not in frame:
                    raise ToolchainError(f"call to {nxt}, outside the generated code")
                gray.add(nxt)
                stack.append((nxt, iter(sorted(calls[nxt]))))
    return {name.split(":")[-1]: d for name, d in depth.items()}
