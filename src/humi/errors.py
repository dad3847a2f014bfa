"""The errors humi raises for users, as a small tree callers can catch (as mink's).

:class:`HumiError` is the root: the CLI prints any of them as one line (``humi: error:
...``) and exits with status 2; anything else is a bug and keeps its traceback. Beneath it:

* :class:`InputError`: an input (file, folder, stream, message) missing, unreadable,
  malformed or implausible; the message names it (:class:`~humi.deploy.protocol.
  ProtocolError`, a link message, is one);
* :class:`OutputError`: an output that cannot be written, or whose writing would replace or
  destroy something (:mod:`humi.cli.outputs`);
* :class:`ConfigError`: options or settings that contradict each other or the data;
  :class:`UnknownNameError` is one that names a choice that does not exist, and carries the valid
  ones (``valid``);
* :class:`MissingDependencyError`: an optional package, model file or device that is not here.

A raise of the root itself is a failure of none of these kinds (a run that keeps no episode).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable


class HumiError(Exception):
    """Bad input or an unmet precondition, explained in one line for the user."""


class InputError(HumiError):
    """An input is missing, unreadable, malformed or implausible."""


class OutputError(HumiError):
    """An output cannot be written, or writing it would replace or destroy something."""


class ConfigError(HumiError):
    """Options or settings contradict each other or the data."""


class UnknownNameError(ConfigError):
    """A name (a layout, a keypoint set, a source kind) that is not among ``valid``."""

    def __init__(self, what: str, name: object, valid: Iterable[str], hint: str = "") -> None:
        self.what, self.name, self.valid = what, name, tuple(valid)
        super().__init__(f"unknown {what} {name!r}; use one of {', '.join(self.valid)}"
                         + (f" ({hint})" if hint else ""))


class ConventionError(HumiError):
    """Data handed on in the wrong convention: keypoints scaled to the robot's a second time,
    or one stage's convention where another's is needed."""


class MissingDependencyError(HumiError):
    """An optional package, model file or device is not here; the message says how to get
    it."""


def warn(message: str) -> None:
    """A fallback the user should know about (``humi: warning: ...`` on stderr)."""
    print(f"humi: warning: {message}", file=sys.stderr)
