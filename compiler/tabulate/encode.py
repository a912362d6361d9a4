"""Steps 3–5 of the build: the table bytes (:func:`build_table`, deterministic), their
verification through the runtime (:func:`~graspaff.compiler.emit.verify.verify_table`, beside
the writer it checks) and the atomic write (:func:`write_table`)."""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Sequence

from graspaff import __version__
from graspaff.atomic import atomic_write_bytes
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.emit.tables import NetworkArrays, table_payload
from graspaff.compiler.emit.verify import verify_table
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import loads_table

from graspaff.compiler.tabulate.base import BuildError, BuildResult, _plain


def built_at_from(recorded: Sequence[str], override: int | None = None) -> int:
    """Build time from the inputs (unix seconds): ``override`` (``--built-at``), else
    ``SOURCE_DATE_EPOCH``, else the newest trial's ``recorded_at``, else 0. Never the clock,
    so that the same inputs give the same bytes."""
    if override is not None:
        return int(override)
    env = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if env:
        try:
            return int(env)
        except ValueError:
            raise BuildError(f"SOURCE_DATE_EPOCH must be an integer, got {env!r}") from None
    newest = 0
    for text in recorded:
        if not text:
            continue
        try:
            t = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            continue
        if t.tzinfo is None:
            t = t.replace(tzinfo=_dt.timezone.utc)
        newest = max(newest, int(t.timestamp()))
    return newest


def build_table(data: Dataset, arrays: Sequence[NetworkArrays], *, default: str, seed: int,
                params: dict, built_at: int, verify: bool = True,
                measured: dict | None = None) -> BuildResult:
    """Encode, load back and verify: :class:`BuildError` for a bad default network,
    :class:`~graspaff.compiler.emit.verify.TableVerifyError` if an answer does not read back.

    ``measured``: the measured features' cut points (:mod:`graspaff.compiler.measure`), the
    payload's optional ``measured`` map; absent (not empty) for a schema without any, so
    such tables keep their bytes.

    ``verify=False`` only encodes (``table`` is then ``None``): for ``graspaff follow``,
    whose every update is re-validated by the server's loader before it is served."""
    names = [a.name for a in arrays]
    if default not in names:
        raise BuildError(f"default network {default!r} is not among the networks built "
                         f"({', '.join(names)})")
    provenance = {"trials_sha256": data.sha256(), "n_trials": data.n_rows,
                  "compiler_version": __version__, "params": _plain(params), "seed": int(seed),
                  "built_at": int(built_at), "schema_sha256": data.schema.sha256()}
    if params.get("protocol") is False:
        provenance["protocol"] = False
    payload = table_payload(data.schema, arrays, default=default, provenance=provenance)
    if measured:
        payload["measured"] = measured
    blob = fmt.encode_table(payload)
    table = None
    if verify:
        table = loads_table(blob, source="<new table>")
        verify_table(table, arrays)
    return BuildResult(data=blob, table=table, arrays=tuple(arrays), payload=payload)


def write_table(path: str | os.PathLike, data: bytes) -> None:
    """Atomically replace ``path`` with ``data`` and check what landed on disk."""
    target = Path(path)
    try:
        atomic_write_bytes(target, data)  # keeps the old file's mode; a new one gets 0666 & ~umask
        on_disk = target.read_bytes()
    except OSError as exc:
        raise BuildError(f"{path}: cannot write the table ({exc.strerror or exc}); the previous "
                         f"file, if any, is unchanged") from None
    if on_disk != data:
        raise BuildError(f"{path}: the file on disk differs from the table just written")
