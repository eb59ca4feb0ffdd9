"""Paths the command lines are given (standard library only, like :mod:`warp_pf.errors`): where a directory
that is still to be made would live.
"""

from __future__ import annotations

from pathlib import Path


def existing_ancestor(p: Path) -> Path:
    """``p`` or its nearest existing parent (where a directory to be made would live)."""
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p
