"""asvctl: trajectory-tracking control of small autonomous surface vessels.

``import asvctl`` registers the gymnasium environment ``asvctl/Tracking-v0`` (see :mod:`asvctl.rl`).
"""

__version__ = "0.1.0"

from . import rl as _rl  # noqa: E402,F401  (registers asvctl/Tracking-v0)
