"""Typed errors raised by the asvctl library.

The CLI turns every :class:`AsvctlError` into one line on stderr and a
non-zero exit; the library never prints or exits.
"""

from __future__ import annotations


class AsvctlError(Exception):
    """Base class of every error asvctl raises on purpose."""


class InputError(AsvctlError, ValueError):
    """Bad user input: an option value, a name, a file's content.

    The message names library arguments (``repeats must be at least 1``). ``argument`` is
    the argument the message starts with, so the CLI can say ``--repeats`` instead;
    ``cli_message`` is the whole message in the CLI's terms where flags also appear in the hint.
    """

    def __init__(self, message: str = "", *, argument: str | None = None, cli_message: str | None = None):
        super().__init__(message)
        self.argument = argument
        self.cli_message = cli_message

    def for_cli(self, flags: dict[str, str] | None = None) -> str:
        """The message with the argument named as its command-line flag (``flags`` maps the exceptions)."""
        if self.cli_message is not None:
            return self.cli_message
        text = str(self)
        arg = self.argument
        if arg and text.startswith(arg):
            flag = (flags or {}).get(arg, "--" + arg.replace("_", "-"))
            text = flag + text[len(arg):]
        return text


class AsvctlWarning(UserWarning):
    """Something the user should know that does not stop the run; the CLI prints it as one line."""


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



class RunFailed(AsvctlError, RuntimeError):
    """A run of a compare raised: the repeats that finished for every controller were kept, and this says
    which run failed and why (exit 2); ``what``: that part alone."""

    def __init__(self, message: str, what: str = ""):
        super().__init__(message)
        self.what = what or message


class PluginError(InputError):
    """A user's plug-in (controller, estimator, plant effect) raised or returned something unusable: the
    plug-in's fault, said in one line (exit 2), not an asvctl internal error."""
