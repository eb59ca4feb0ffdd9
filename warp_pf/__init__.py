"""warp_pf: GPU-batched multi-phase-field simulator of confluent active monolayers.

Model of Loewe, Chiang, Marenduzzo & Marchetti, PRL 125, 038003 (2020).
"""

from ._version import __version__
from .geometry import Box, paper_box, triangular_lattice
from .params import ConfigError, ModelParams, Numerics, stability
from .simulator import Simulator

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
