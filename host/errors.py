"""Errors raised by the host side (scenarios, analysis, supervisor) on purpose.

Every user-facing failure derives from :class:`HostError`, so command-line tools can print one
``error:`` line for these and let real bugs show their traceback::

    Exception (Python standard library)
     +-- HostError
         +-- ScenarioError (also a ValueError)
         +-- TimeSeriesError (also a ValueError)
         +-- UsageError (the command line is wrong: exit status 2)
"""

from __future__ import annotations

from os import PathLike


class HostError(Exception):
    """Base of every error the host tools raise on purpose.

    Example scenarios:
    - a scenario file that does not parse or names an unknown setting;
    - a recorded time series that lacks a signal a metric needs.
    """


class ScenarioError(HostError, ValueError):
    """A scenario file is missing, malformed, or holds a value the schema does not allow.

    The message names the file, the offending key (dotted, with list indices) and the reason:

        >>> str(ScenarioError("scenarios/x.toml", "load.steps[0].t_s",
        ...                   "time 0.9 s is outside the run (0 to 0.6 s)"))
        "scenarios/x.toml: key 'load.steps[0].t_s': time 0.9 s is outside the run (0 to 0.6 s)"

    Example scenarios:
    - the file does not exist, or is not valid TOML (``key`` is None then);
    - an unknown key at any level, e.g. ``speed[0].target`` instead of ``target_rad_s``;
    - a value of the wrong type (a string where seconds are expected);
    - a time outside ``[0, duration_s]``, a window that ends before it starts;
    - an unknown metric, controller, drive setting or window event kind;
    - two windows that both produce the same metric key.

    Attributes
    ----------
    path : str
        The scenario file as given.
    key : str or None
        Dotted key path inside the file, or None for file-level problems.
    reason : str
        What is wrong, in words.
    """

    def __init__(self, path: str | PathLike[str], key: str | None, reason: str) -> None:
        self.path = str(path)
        self.key = key
        self.reason = reason
        where = f"{self.path}: key '{key}'" if key else self.path
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):  # keep picklable despite the custom __init__
        return (type(self), (self.path, self.key, self.reason))


class TimeSeriesError(HostError, ValueError):
    """A time series handed to the analysis is unusable.

    Example scenarios:
    - a signal the requested metrics need (e.g. ``T_e`` for the phase lag) is absent;
    - signals of different lengths, or a time axis that is not increasing.
    """


class UsageError(HostError):
    """The command line asks for something contradictory or invalid (exit status 2, like argparse).

    The message names the argument, e.g. ``--gains paper-table conflicts with --set gains=equations``.

    Example scenarios:
    - the same drive setting given twice with different values (``--gains`` and ``--set gains=``);
    - a ``--set`` value of the wrong type or out of range;
    - ``--log`` (one file) with several controllers.
    """
