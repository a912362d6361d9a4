"""Measured features in the C export: the cut points as `static const` arrays and
`PREFIX_bin`, compiled with gcc -Wall -Wextra -Werror -pedantic (and the conversion
warnings), answering — through the C's own binning and lookups — exactly what the Python
runtime answers for the raw number, at 100,000 probe values (cut points, their neighbouring
doubles, the range's ends, NaN, ±inf, beyond the range), integer only."""

import re
import shutil
import struct
import subprocess

import pytest

from graspaff.compiler.emit.export_c import generate, write_export
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import load_table

from tests.measured.answer.test_query_bins import probe_values

GCC = shutil.which("gcc")
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion",
         "-Wsign-conversion", "-Wshadow", "-Wstrict-prototypes", "-Wmissing-prototypes",
         "-Wdouble-promotion"]

HARNESS = r"""
#include <stdio.h>
#include <inttypes.h>
#include "gx.h"
int main(void)
{
    unsigned net, tex, act;
    unsigned long long bits;
    uint8_t obj[GX_N_OBJECT_VARS], a[GX_N_ACTION_VARS], code;
    uint16_t out[GX_N_OUTCOMES];
    while (scanf("%u %llx %u %u", &net, &bits, &tex, &act) == 4) {
        if (gx_bin(0u, (uint64_t)bits, &code) != 0) { return 3; }
        obj[0] = code;
        obj[1] = (uint8_t)tex;
        a[0] = (uint8_t)act;
        if (gx_stability(net, obj, a, out) != 0) { return 4; }
        printf("%u %u %u\n", (unsigned)code, (unsigned)out[0], (unsigned)out[1]);
    }
    return 0;
}
"""


def _bits(x: float) -> str:
    return f"{struct.unpack('<Q', struct.pack('<d', x))[0]:x}"


@pytest.mark.skipif(GCC is None, reason="no host C compiler (gcc)")
@pytest.mark.parametrize("which", ["given_table", "learned_table"])
def test_c_binning_answers_as_the_runtime(which, request, tmp_path):
    path = request.getfixturevalue(which)[0]
    contents = fmt.decode_table(path.read_bytes())
    result = generate(contents, "gx")
    write_export(result, tmp_path)
    code = re.sub(r"/\*.*?\*/", "", result.header + result.source, flags=re.S)
    assert not re.search(r"\b(float|double)\b", code)          # integer only
    assert "static const uint64_t gx_bin_keys" in result.source
    (tmp_path / "main.c").write_text(HARNESS)
    exe = tmp_path / "harness"
    build = subprocess.run([GCC, *FLAGS, f"-I{tmp_path}", str(tmp_path / "gx.c"),
                            str(tmp_path / "main.c"), "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0 and not build.stderr, build.stderr
    t = load_table(path)
    b = t.measured["height"]
    vals = probe_values(b, 100_000, seed=7) + [-0.0, 0.0, 5e-324, -5e-324]
    rows = [(k % len(t.networks), x, k % 2, (k // 2) % t.n_actions) for k, x in enumerate(vals)]
    stdin = "".join(f"{n} {_bits(x)} {tex} {a}\n" for n, x, tex, a in rows)
    run = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == len(rows)
    unknown = 15
    for (net, x, tex, a), line in zip(rows, lines):
        c, p0, p1 = (int(v) for v in line.split())
        want = b.code(x)
        assert c == (unknown if want is None else want), (x, c, want)
        py = t.stability_raw(t.object_index([x, tex]), t.action_index(a), net)
        assert (p0, p1) == tuple(py), (x, net)


def test_tables_without_measured_features_export_as_before():
    from graspaff.runtime.table.lookup import default_table_path
    r = generate(fmt.decode_table(default_table_path().read_bytes()), "grasp")
    assert "_bin" not in r.header and "bin_keys" not in r.source
