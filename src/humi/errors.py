"""The error type that every user-facing failure in humi raises.

The CLI prints a :class:`HumiError` as one line (``humi: error: ...``) and exits with
status 2; anything else is a bug and keeps its traceback.
"""


import sys


class HumiError(Exception):
    """Bad input or an unmet precondition, explained in one line for the user."""


def warn(message: str) -> None:
    """A fallback the user should know about (``humi: warning: ...`` on stderr)."""
    print(f"humi: warning: {message}", file=sys.stderr)
