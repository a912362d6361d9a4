"""Bad table files: each kind of damage is refused with its own error class and message.

Most cases edit a valid payload and then re-sign it (fresh SHA-256), so the loader gets past
the checksum and has to find the specific problem itself.
"""

from __future__ import annotations

import copy
import hashlib

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from graspaff.runtime import errors as E
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import default_table_path, load_table, loads_table


@pytest.fixture(scope="module")
def good() -> bytes:
    return default_table_path().read_bytes()


@pytest.fixture()
def payload(good) -> dict:
    return msgpack.unpackb(msgpack.unpackb(good, raw=False)["payload"], raw=False)


def container(body: bytes, *, version=fmt.FORMAT_VERSION, digest: bytes | None = None,
              fmt_name=fmt.FORMAT_NAME, extra: dict | None = None) -> bytes:
    box = {"format": fmt_name, "version": version,
           "sha256": hashlib.sha256(body).digest() if digest is None else digest,
           "payload": body}
    box.update(extra or {})
    return msgpack.packb(box, use_bin_type=True)


def signed(payload: dict) -> bytes:
    """A container around ``payload`` with a correct checksum (no validation)."""
    return container(msgpack.packb(payload, use_bin_type=True))


def refused(data: bytes, cls, match: str | None = None, **kw):
    with pytest.raises(E.TableError) as info:
        loads_table(data, **kw)
    assert type(info.value) is cls, f"{type(info.value).__name__}: {info.value}"
    if match:
        assert match in str(info.value), str(info.value)
    return info.value


def test_the_good_table_loads_and_resigning_alone_changes_nothing(good, payload):
    assert loads_table(good).checksum == loads_table(signed(payload)).checksum


def test_truncated(good):
    for n in [0, 1, 2, 5, 10, 30, 60, 100, 1000, len(good) // 2, len(good) - 100, len(good) - 1]:
        refused(good[:n], E.TruncatedTableError, "empty" if n == 0 else "ends after")


def test_corrupted_bytes():
    refused(b"\xc1", E.CorruptTableError, "not valid msgpack")           # reserved msgpack byte
    refused(b"\x81\xc1\x00", E.CorruptTableError)
    refused(msgpack.packb({"format": fmt.FORMAT_NAME, "version": fmt.FORMAT_VERSION, "sha256": "x" * 32,
                           "payload": b""}), E.CorruptTableError, "'sha256' must be binary")
    refused(msgpack.packb({"format": fmt.FORMAT_NAME, "version": fmt.FORMAT_VERSION, "sha256": b"x" * 31,
                           "payload": b""}), E.CorruptTableError, "32")


def test_trailing_bytes(good):
    refused(good + b"\x00", E.CorruptTableError, "1 unexpected bytes")


def test_not_a_table():
    refused(msgpack.packb([1, 2, 3]), E.NotATableError, "not a graspaff table")
    refused(msgpack.packb({"format": "something-else", "version": 1}), E.NotATableError,
            "'something-else'")
    refused(b"\x07", E.NotATableError)  # a valid msgpack int
    # A text file decodes as a run of msgpack ints: it is not a table, not a corrupt one.
    refused(b"robot-controller-7\n", E.NotATableError, "does not start with a msgpack map")


def test_wrong_version(payload):
    body = msgpack.packb(payload, use_bin_type=True)
    newer, older = fmt.FORMAT_VERSION + 1, fmt.FORMAT_VERSION - 1
    err = refused(container(body, version=newer), E.TableVersionError, f"version {newer};")
    assert "newer graspaff" in str(err) and "damaged" not in str(err)
    assert "rebuild it" in str(refused(container(body, version=older), E.TableVersionError))
    # The version is read before the checksum: a future file is not called "damaged".
    refused(container(body, version=newer, digest=b"\x00" * 32), E.TableVersionError)


def test_a_damaged_version_or_format_key_is_damage_not_a_mismatch(payload):
    body = msgpack.packb(payload, use_bin_type=True)
    for bad, shown in (("1", "str '1'"), (True, "bool True"), (1.0, "float 1.0"), (b"\x01", "bytes"),
                       ([1], "list [1]")):
        err = refused(container(body, version=bad), E.CorruptTableError, "'version' is " + shown)
        assert "damaged" in str(err) and "rebuild" not in str(err)
    box = msgpack.unpackb(container(body), raw=False)
    del box["version"]
    refused(msgpack.packb(box, use_bin_type=True), E.MissingBlockError, "no 'version' field")
    for bad, shown in ((7, "int 7"), (b"graspaff-table", "bytes"), ([fmt.FORMAT_NAME], "list")):
        err = refused(container(body, fmt_name=bad), E.CorruptTableError, "'format' is " + shown)
        assert "damaged" in str(err)
    # a string naming another format is another kind of file, not damage
    refused(container(body, fmt_name="graspaff-tablf"), E.NotATableError, "'graspaff-tablf'")


def test_wrong_checksum(good, payload):
    body = msgpack.packb(payload, use_bin_type=True)
    refused(container(body, digest=b"\x00" * 32), E.ChecksumError, "checksum mismatch")
    # One flipped bit inside the payload.
    box = msgpack.unpackb(good, raw=False)
    pl = bytearray(box["payload"])
    pl[len(pl) // 2] ^= 0x10
    refused(container(bytes(pl), digest=box["sha256"]), E.ChecksumError)


def test_oversized_fields(good, payload):
    refused(good, E.TableLimitError, "at most 1000", limits=fmt.Limits(max_file_bytes=1000))
    p = copy.deepcopy(payload)
    p["schema"]["description"] = "x" * 70000
    refused(signed(p), E.TableLimitError, "longer than the loader accepts")
    refused(good, E.TableLimitError, "max_bin_len", limits=fmt.Limits(max_bin_len=1000))
    refused(good, E.TableLimitError, "at most 2", limits=fmt.Limits(max_networks=2))
    refused(good, E.TableLimitError, "rows", limits=fmt.Limits(max_block_rows=10))
    refused(good, E.TableLimitError, "at most 4", limits=fmt.Limits(max_variables=4))
    refused(good, E.TableLimitError, "longer than", limits=fmt.Limits(max_str_len=8))
    refused(good, E.TableLimitError, "longer than", limits=fmt.Limits(max_array_len=3))


def test_a_header_claiming_more_than_the_file_holds_is_truncated():
    # A 4 GiB binary announced in a 44-byte file: nothing is allocated, the file is short.
    refused(b"\x84\xa6format\xaegraspaff-table\xa7version\x01\xa6sha256\xc6\xff\xff\xff\xff",
            E.TruncatedTableError)


def test_missing_blocks(payload):
    for key in ("schema", "space", "fixed_point", "provenance", "networks", "default_network",
                "blocks"):
        p = copy.deepcopy(payload)
        del p[key]
        refused(signed(p), E.MissingBlockError, repr(key))
    p = copy.deepcopy(payload)
    del p["networks"][1]["blocks"]["pea"]
    refused(signed(p), E.MissingBlockError, "dpmcmc")
    p = copy.deepcopy(payload)
    p["networks"][0]["blocks"]["support"] = 99
    refused(signed(p), E.MissingBlockError, "refers to block 99")
    p = copy.deepcopy(payload)
    del p["provenance"]["trials_sha256"]
    refused(signed(p), E.MissingBlockError, "trials_sha256")
    p = copy.deepcopy(payload)
    p["networks"] = []
    refused(signed(p), E.MissingBlockError, "no network")
    refused(msgpack.packb({"format": fmt.FORMAT_NAME, "version": fmt.FORMAT_VERSION, "sha256": b"x" * 32}),
            E.MissingBlockError, "'payload'")


def test_schema_that_does_not_match_the_strides(payload):
    p = copy.deepcopy(payload)
    p["space"]["object_strides"] = [96, 32, 8, 2, 1]
    refused(signed(p), E.StrideMismatchError, "object_strides")
    # A state added to the schema: its strides no longer follow.
    p = copy.deepcopy(payload)
    var = p["schema"]["variables"][2]
    var["states"].append("gooey")
    var["labels"].append("gooey")
    refused(signed(p), E.StrideMismatchError, "[5, 3, 5, 4, 4]")
    p = copy.deepcopy(payload)
    p["space"]["action_vars"] = ["probe", "grasp"]
    refused(signed(p), E.StrideMismatchError, "action_vars")
    p = copy.deepcopy(payload)
    p["space"]["n_object_points"] = 216
    refused(signed(p), E.StrideMismatchError, "n_object_points")
    p = copy.deepcopy(payload)
    blk = p["blocks"][0]
    blk["strides"] = [s * 2 for s in blk["strides"]]
    refused(signed(p), E.StrideMismatchError, "blocks[0]")
    p = copy.deepcopy(payload)
    p["blocks"][0]["axes"] = [3, 1]
    refused(signed(p), E.StrideMismatchError, "axes")


def test_inconsistent_blocks_are_corrupt(payload):
    p = copy.deepcopy(payload)
    blk = p["blocks"][0]
    data = bytearray(blk["data"])
    data[0] ^= 0x01  # first row no longer sums to the scale
    blk["data"] = bytes(data)
    refused(signed(p), E.CorruptTableError, "sums to")
    p = copy.deepcopy(payload)
    p["blocks"][0]["data"] = p["blocks"][0]["data"][:-2]
    refused(signed(p), E.CorruptTableError, "expected")
    p = copy.deepcopy(payload)
    refs = p["networks"][0]["blocks"]
    refs["pda"], refs["pea"] = refs["stability"], refs["pda"]
    refused(signed(p), E.CorruptTableError, "is a stability block")
    p = copy.deepcopy(payload)
    p["blocks"][0]["dtype"] = "f32"
    refused(signed(p), E.CorruptTableError, "dtype")
    p = copy.deepcopy(payload)
    p["schema"]["goal"] = "shape"
    refused(signed(p), E.CorruptTableError, "not an effect variable")
    p = copy.deepcopy(payload)
    p["default_network"] = 7
    refused(signed(p), E.CorruptTableError, "default_network")
    p = copy.deepcopy(payload)
    p["networks"][1]["name"] = "dp"
    refused(signed(p), E.CorruptTableError, "duplicate network")
    p = copy.deepcopy(payload)
    p["schema"]["catalog"][0][1] = [9, 0, 0, 0, 0]
    refused(signed(p), E.CorruptTableError, "catalog[0]")
    p = copy.deepcopy(payload)
    p["fixed_point"]["scale"] = 0
    refused(signed(p), E.CorruptTableError, "scale")
    refused(signed([1, 2]), E.CorruptTableError, "expected a map")


def test_each_kind_has_its_own_class_and_code():
    kinds = [E.TableReadError, E.TruncatedTableError, E.CorruptTableError, E.NotATableError,
             E.TableVersionError, E.ChecksumError, E.TableLimitError, E.MissingBlockError,
             E.StrideMismatchError]
    assert len({k.code for k in kinds}) == len(kinds)
    for k in kinds:
        assert issubclass(k, E.TableError) and issubclass(k, E.GraspaffError)


def test_errors_from_a_path_name_the_file(tmp_path, good):
    p = tmp_path / "bad.msgpack"
    p.write_bytes(good[:-1])
    with pytest.raises(E.TruncatedTableError, match=str(p)):
        load_table(p)
    p.write_bytes(good + b"!")
    with pytest.raises(E.CorruptTableError, match=str(p)):
        load_table(p)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_any_single_byte_change_is_refused_with_a_table_error(good, data):
    pos = data.draw(st.integers(0, len(good) - 1))
    val = data.draw(st.integers(0, 255).filter(lambda v: v != good[pos]))
    bad = good[:pos] + bytes([val]) + good[pos + 1:]
    with pytest.raises(E.TableError):
        loads_table(bad)


def _paths(obj, prefix=()):
    """Every (container, key) path of a nested payload, for targeted mutation."""
    out = []
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        if len(out) < 5000 and not isinstance(v, (bytes, str)):
            out.extend(_paths(v, prefix + (k,)))
    return out


JUNK = st.one_of(st.none(), st.booleans(), st.integers(-2**40, 2**40), st.floats(allow_nan=False),
                 st.text(max_size=5), st.binary(max_size=8),
                 st.lists(st.integers(-3, 3), max_size=4),
                 st.dictionaries(st.text(max_size=3), st.integers(0, 3), max_size=2))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_any_mutated_field_is_refused_or_harmless(payload, data):
    """Replace one field anywhere in a valid payload (then re-sign it): the loader either
    accepts a still-valid table or raises a TableError — never another exception."""
    paths = _paths(payload)
    path = data.draw(st.sampled_from(paths))
    p = copy.deepcopy(payload)
    node = p
    for k in path[:-1]:
        node = node[k]
    if data.draw(st.booleans()) and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = data.draw(JUNK)
    try:
        t = loads_table(signed(p))
    except E.TableError:
        return
    # Accepted: then it must answer like a table.
    t.stability_raw(0, 0, 0)
    t.pda_raw(t.n_object_points - 1, t.default_network)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_are_refused_with_a_table_error(blob):
    with pytest.raises(E.TableError):
        loads_table(blob)
