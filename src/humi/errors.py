"""The error type that every user-facing failure in humi raises.

The CLI prints a :class:`HumiError` as one line (``humi: error: ...``) and exits with
status 2; anything else is a bug and keeps its traceback.
"""


class HumiError(Exception):
    """Bad input or an unmet precondition, explained in one line for the user."""
