"""Hot reload: a new table file is picked up atomically; a bad one is refused with a logged
reason and the old table keeps serving; readers always see one whole table."""

from __future__ import annotations

import pytest

import graspaff.runtime as rt


def _replace(path, data: bytes) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)  # what graspaff build does: a new inode, complete before it appears


def test_holder_swaps_new_tables_and_refuses_bad_ones(default_build, tmp_path, caplog):
    first = rt.default_table_path().read_bytes()
    second = default_build[0].data
    path = tmp_path / "grasp.msgpack"
    path.write_bytes(first)
    swapped = []
    holder = rt.TableHolder(path, on_swap=swapped.append)
    old = holder.table
    assert holder.generation == 1 and holder.last_error is None
    assert holder.maybe_reload() is False and holder.table is old

    _replace(path, second)
    assert holder.maybe_reload() is True
    assert holder.table.checksum == rt.loads_table(second).checksum != old.checksum
    assert holder.generation == 2 and swapped == [holder.table]

    caplog.set_level("WARNING", logger="graspaff.runtime.table.reload")
    serving = holder.table
    _replace(path, second[: len(second) // 2])
    assert holder.maybe_reload() is False
    assert holder.table is serving
    assert isinstance(holder.last_error, rt.errors.TruncatedTableError)
    assert any("refused new table" in r.getMessage() and "ends after" in r.getMessage()
               for r in caplog.records)
    n_logged = len(caplog.records)
    assert holder.maybe_reload() is False and len(caplog.records) == n_logged  # not retried

    _replace(path, second[:-1] + bytes([second[-1] ^ 1]))  # flipped bit: checksum
    assert holder.maybe_reload() is False
    assert isinstance(holder.last_error, rt.errors.ChecksumError)
    assert holder.table is serving

    path.write_bytes(first)  # in place: same inode, new size and mtime
    assert holder.maybe_reload() is True and holder.table.checksum == old.checksum
    assert holder.last_error is None and holder.generation == 3

    path.unlink()
    assert holder.maybe_reload() is False and holder.table.checksum == old.checksum
    assert any("disappeared" in r.getMessage() for r in caplog.records)
    path.write_bytes(second)
    assert holder.maybe_reload() is True


def test_holder_needs_a_good_first_table(tmp_path):
    path = tmp_path / "bad.msgpack"
    path.write_bytes(b"\xc1")
    with pytest.raises(rt.errors.CorruptTableError):
        rt.TableHolder(path)
    with pytest.raises(rt.errors.TableReadError):
        rt.TableHolder(tmp_path / "missing.msgpack")


def test_readers_see_whole_tables_while_swaps_happen(default_build, tmp_path):
    import threading
    import time
    tables = [rt.default_table_path().read_bytes(), default_build[0].data]
    sums = {rt.loads_table(b).checksum: rt.loads_table(b) for b in tables}
    path = tmp_path / "grasp.msgpack"
    path.write_bytes(tables[0])
    holder = rt.TableHolder(path)
    stop, problems = threading.Event(), []

    def reader():
        while not stop.is_set():
            time.sleep(0)  # let the loader run: this checks consistency, not throughput
            t = holder.table  # one table per request
            try:
                ref = sums[t.checksum]
                assert t.stability("bottle", 3) == ref.stability("bottle", 3)
            except Exception as exc:  # pragma: no cover - reported below
                problems.append(exc)

    threads = [threading.Thread(target=reader) for _ in range(2)]
    n_swaps = 10
    for th in threads:
        th.start()
    try:
        for k in range(n_swaps):
            _replace(path, tables[(k + 1) % 2])
            assert holder.maybe_reload() is True
    finally:
        stop.set()
        for th in threads:
            th.join()
    assert not problems and holder.generation == n_swaps + 1


def test_holder_min_interval_limits_the_stat_calls(default_build, tmp_path, monkeypatch):
    path = tmp_path / "grasp.msgpack"
    path.write_bytes(rt.default_table_path().read_bytes())
    holder = rt.TableHolder(path, min_interval=60.0)
    assert holder.maybe_reload() is False  # first look: unchanged
    _replace(path, default_build[0].data)
    assert holder.maybe_reload() is False  # within the interval: not even a stat
    holder._next_look = 0.0                 # the interval has passed
    assert holder.maybe_reload() is True and holder.generation == 2


# --- graspaff query ----------------------------------------------------------------------------
