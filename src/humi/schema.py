r"""Format versions, and the one check every reader makes of them.

Each stored format records ``"humi.<format>/<n>"`` where it is stored (a JSON field, a zarr
attribute, a checkpoint key, ONNX metadata), and each reader compares it with the version it
reads through :func:`check_schema`, as lerobot checks its datasets' ``codebase_version``: one
check, whose error says what the file is and the way forward. A version is bumped when what
the format holds changes.
"""

from __future__ import annotations

from pathlib import Path

from humi.errors import InputError


class SchemaError(InputError):
    """A stored file of another format, or of another version of its format."""

    def __init__(self, message: str, found: object, expected: str) -> None:
        super().__init__(message)
        self.found, self.expected = found, expected


def parse_schema(schema: object) -> tuple[str, int] | None:
    """``("humi.<format>", n)`` of ``"humi.<format>/<n>"``, or None for anything else."""
    if not isinstance(schema, str) or "/" not in schema:
        return None
    name, _, version = schema.rpartition("/")
    if not name.startswith("humi.") or not version.isdigit():
        return None
    return name, int(version)


def check_schema(found: object, expected: str, where: str | Path, what: str,
                 remedy: str) -> None:
    """Raise :class:`SchemaError` unless ``found`` is ``expected``.

    ``where``: the file; ``what``: what it should be ("a robot calibration"); ``remedy``:
    how to make one this humi reads ("write one with humi calibrate robot"). An older
    version of the format is named as such (the remedy makes it anew), a newer one asks for
    a newer humi, anything else is not that format at all."""
    if found == expected:
        return
    mine, theirs = parse_schema(expected), parse_schema(found)
    if mine is None:
        raise ValueError(f"{expected!r} is not a humi schema")
    if theirs is None or theirs[0] != mine[0]:
        raise SchemaError(f"{where}: not {what} (schema {found!r}, expected {expected!r}); "
                          f"{remedy}", found, expected)
    if theirs[1] < mine[1]:
        raise SchemaError(f"{where}: {what} of an older humi (schema {found}; this humi "
                          f"reads {expected}); {remedy}", found, expected)
    raise SchemaError(f"{where}: {what} of a newer humi (schema {found}; this humi reads "
                      f"{expected}); upgrade humi to read it", found, expected)
