"""Exception hierarchy of oins.

Every validation failure raises a subclass of :class:`OinsError` whose message names the
parameter (file, key, line or sample index), what was expected and what was found. The
CLI turns any :class:`OinsError` into one line on stderr and exit status 2.
"""

from __future__ import annotations


class OinsError(Exception):
    """Base class of all errors raised deliberately by oins."""


class ValidationError(OinsError, ValueError):
    """A value is out of range, of the wrong shape, or inconsistent.

    Parameters
    ----------
    name : str
        The parameter, key or column at fault.
    expected : str
        What was expected, in words.
    actual : object
        What was found.
    where : str, optional
        File, line or sample index.
    """

    def __init__(self, name: str, expected: str, actual: object = None, where: str | None = None):
        self.name = name
        self.expected = expected
        self.actual = actual
        self.where = where
        msg = f"{name}: expected {expected}"
        if actual is not None:
            msg += f", got {actual!r}"
        if where:
            msg = f"{where}: {msg}"
        super().__init__(msg)


class ScenarioError(OinsError):
    """A scenario file cannot be read or does not validate (message names file and key)."""


class DataFormatError(OinsError):
    """An input data file (almanac, DEM, CSV) is malformed (message names file and line)."""

    def __init__(self, path: object, line: int | None, message: str):
        self.path = str(path)
        self.line = line
        where = f"{self.path}" + (f", line {line}" if line is not None else "")
        super().__init__(f"{where}: {message}")


class InputError(OinsError):
    """A time series given to a model (IMU samples, measurements) is unusable."""
