"""The generated C as a firmware build sees it: warning-free under strict flags on the host
and for Cortex-M4 -Os, no library call at all (so no I/O, no heap, no floating-point
helpers), no RAM, no recursion and a bounded stack, small enough for the flash budget, and
two exports with different prefixes link into one program."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from graspaff.compiler.emit import c_toolchain as T
from graspaff.compiler.emit.export_c import generate, write_export
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import default_table_path

HOST = T.host()
ARM = T.arm()
needs_gcc = pytest.mark.skipif(HOST is None, reason="no host C compiler (gcc) on this machine")
needs_arm = pytest.mark.skipif(ARM is None, reason="arm-none-eabi-gcc not installed "
                               "(Debian: apt-get install gcc-arm-none-eabi)")
# beyond -Wall -Wextra -pedantic: what firmware projects commonly turn on
EXTRA_WARNINGS = ("-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wstrict-prototypes",
                  "-Wmissing-prototypes", "-Wcast-align=strict", "-Wcast-qual", "-Wundef",
                  "-Wredundant-decls", "-Wswitch-default", "-Wdouble-promotion", "-Wvla")
FLASH_BUDGET = 64 * 1024


@pytest.fixture(scope="module")
def contents():
    return fmt.decode_table(default_table_path().read_bytes())


@pytest.fixture(scope="module")
def exported(contents, tmp_path_factory):
    folder = tmp_path_factory.mktemp("c")
    result = generate(contents, "grasp")
    write_export(result, folder)
    return result, folder


def test_deterministic_and_free_of_floating_point(contents, exported):
    result, _ = exported
    again = generate(contents, "grasp")
    assert (again.header, again.source) == (result.header, result.source)
    for text in (result.header, result.source):
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)      # comments may say "float"
        assert not re.search(r"\b(float|double|malloc|free|printf|stdio)\b", code)


@needs_gcc
def test_host_build_is_warning_free_with_strict_flags(exported, tmp_path):
    result, folder = exported
    obj = HOST.compile([folder / "grasp.c"], tmp_path / "g.o", extra=EXTRA_WARNINGS)
    assert HOST.undefined_symbols(obj) == []
    # the header alone, from C++ (a firmware in C++ includes it too)
    cpp = tmp_path / "use.cpp"
    cpp.write_text('#include "grasp.h"\nint main() { grasp_frame f[GRASP_MAX_FRAMES]; '
                   'uint8_t d[8] = {0}; return grasp_handle_frame(GRASP_BASE_ID, d, 8, f, GRASP_MAX_FRAMES) < 0; }\n')
    if shutil.which("g++"):
        gxx = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic",
                              f"-I{folder}", "-fsyntax-only", str(cpp)], capture_output=True, text=True)
        assert gxx.returncode == 0 and not gxx.stderr, gxx.stderr


@needs_arm
def test_cortex_m4_build_fits_the_budget(exported, tmp_path):
    result, folder = exported
    obj = ARM.compile([folder / "grasp.c"], tmp_path / "g.o", extra=("-fcallgraph-info=su",))
    # no call outside the generated code: no I/O, no heap, no soft-float helpers (__aeabi_f*/d*)
    assert ARM.undefined_symbols(obj) == []
    sizes = T.measure_object(ARM, obj)
    assert sizes.ram == 0
    assert result.data_bytes < sizes.flash <= FLASH_BUDGET, sizes
    stack = T.worst_stack(obj.with_suffix(".ci"))
    assert 0 < stack["grasp_handle_frame"] <= 256, stack


@needs_arm
def test_cortex_m4_build_of_another_schema(tmp_path):
    from test_export_c import _other_table_bytes
    c = fmt.decode_table(_other_table_bytes(tmp_path))
    write_export(generate(c, "push3"), tmp_path / "c")
    obj = ARM.compile([tmp_path / "c" / "push3.c"], tmp_path / "p.o", extra=EXTRA_WARNINGS)
    assert ARM.undefined_symbols(obj) == [] and T.measure_object(ARM, obj).ram == 0


@needs_gcc
def test_stack_check_finds_recursion(tmp_path):
    """The call-graph check can fail: a recursive function is reported."""
    src = tmp_path / "r.c"
    src.write_text("unsigned f(unsigned n);\nunsigned f(unsigned n) { return n ? n + f(n - 1) : 0u; }\n")
    obj = HOST.compile([src], tmp_path / "r.o", extra=("-O0", "-fcallgraph-info=su"))
    with pytest.raises(T.ToolchainError, match="recursion"):
        T.worst_stack(obj.with_suffix(".ci"))


@needs_gcc
def test_two_exports_link_into_one_program(contents, tmp_path):
    """Two tables, two prefixes, one firmware: no clashing symbol; each answers on its base."""
    from proto_support import synthetic_table_bytes
    write_export(generate(contents, "left"), tmp_path)
    write_export(generate(fmt.decode_table(synthetic_table_bytes(seed=1)), "right"), tmp_path)
    main = tmp_path / "main.c"
    main.write_text(
        '#include <stdio.h>\n#include "left.h"\n#include "right.h"\n'
        "int main(void) {\n"
        "    left_frame a[LEFT_MAX_FRAMES]; right_frame b[RIGHT_MAX_FRAMES];\n"
        "    const uint8_t info[8] = {9, 0, 0, 0, 0, 0, 0, 0};\n"
        "    int na = left_handle_frame(0x604u, info, 8, a, LEFT_MAX_FRAMES);\n"
        "    int nb = right_handle_frame(0x704u, info, 8, b, RIGHT_MAX_FRAMES);\n"
        '    printf("%d %d %x %x\\n", na, nb, a[0].id, b[0].id);\n'
        "    return 0;\n}\n")
    exe = HOST.compile([main, tmp_path / "left.c", tmp_path / "right.c"], tmp_path / "both",
                       link=True, extra=("-DRIGHT_BASE_ID=0x700u",), include=[str(tmp_path)])
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["2", "2", "614", "714"]
