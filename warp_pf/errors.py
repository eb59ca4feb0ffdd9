"""The package's refusal: :class:`ConfigError` (a leaf module, standard library only).

It lives apart from :mod:`warp_pf.params` (which re-exports it) so that the command lines' shared parts
(:mod:`warp_pf.cli`) can raise it before NumPy is imported: ``python -m warp_pf.sweep`` installs its SIGTERM
handler first, and everything that handler's module imports must import in milliseconds.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A setting is out of its allowed range; the message names field, value and range."""
