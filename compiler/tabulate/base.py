"""What every step of the build shares: the network names and their methods, the default
settings, the build's error and result, and plain-data conversion for the provenance."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from graspaff.compiler.settings import BuildSettings
from graspaff.compiler.emit.tables import NetworkArrays, network_sizes
from graspaff.errors import GraspaffError
from graspaff.runtime.table.lookup import Table

# Table network name -> structure method; "bma" averages the DP+MCMC sample.
NETWORK_METHODS = {"dp": "dp", "dpmcmc": "dpmcmc", "k2": "k2", "en": "en", "bma": "dpmcmc"}
DEFAULT_NETWORKS = ("dp", "dpmcmc", "k2", "en", "bma")

Progress = Callable[[str], None]

DEFAULT_BUILD = BuildSettings(networks=DEFAULT_NETWORKS, default="dp")


class BuildError(GraspaffError):
    """A table could not be built or failed its verification (nothing was written)."""


@dataclass(frozen=True, eq=False)
class BuildResult:
    """What :func:`build_table` produced: the file bytes, the loaded table, the exact arrays
    it was verified against and the payload (for sizes)."""

    data: bytes
    table: Table | None   # None when built with verify=False
    arrays: tuple[NetworkArrays, ...]
    payload: dict

    def sizes(self) -> dict[str, int]:
        """Bytes per network (its blocks and metadata; see :func:`network_sizes`)."""
        return network_sizes(self.payload)


def _plain(obj):
    """JSON-like plain data (arrays → lists, tuples → lists, numpy scalars → numbers)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(x) for x in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)
