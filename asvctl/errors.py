"""Typed errors raised by the asvctl library.

The CLI turns every :class:`AsvctlError` into one line on stderr and a
non-zero exit; the library never prints or exits.
"""

from __future__ import annotations


class AsvctlError(Exception):
    """Base class of every error asvctl raises on purpose."""


class InputError(AsvctlError, ValueError):
    """Bad user input: an option value, a name, a file's content."""


class LogFormatError(InputError):
    """A Parquet log that is missing columns, has bad values or bad time stamps."""


class VesselFileError(InputError):
    """A vessel file that is not valid JSON or violates the ``asvctl.vessel/1`` schema."""


class ScenarioError(InputError):
    """A scenario name or scenario file that cannot be used."""


class IdentificationError(AsvctlError, RuntimeError):
    """Identification cannot give a trustworthy fit from the data given."""


class PolicyError(InputError):
    """A policy file that is missing, unreadable or does not match the vessel/observation."""

