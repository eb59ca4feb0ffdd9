"""warp_pf: GPU-batched multi-phase-field simulator of confluent active monolayers.

Model of Loewe, Chiang, Marenduzzo & Marchetti, PRL 125, 038003 (2020).

The names below are loaded on first use, so importing a part of the package that does not
simulate (``warp_pf.analysis``, ``warp_pf.config``) does not import Warp or the kernels.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ._version import __version__

_WHERE = {
    "Box": "geometry",
    "paper_box": "geometry",
    "triangular_lattice": "geometry",
    "ConfigError": "params",
    "ModelParams": "params",
    "Numerics": "params",
    "stability": "params",
    "Simulator": "simulator",
}

if TYPE_CHECKING:
    from .geometry import Box, paper_box, triangular_lattice
    from .params import ConfigError, ModelParams, Numerics, stability
    from .simulator import Simulator


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'warp_pf' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "Box",
    "ConfigError",
    "ModelParams",
    "Numerics",
    "Simulator",
    "paper_box",
    "stability",
    "triangular_lattice",
    "__version__",
]
