"""asvctl: trajectory-tracking control of small autonomous surface vessels."""

__version__ = "0.1.0"
