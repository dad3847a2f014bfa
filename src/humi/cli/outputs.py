"""The one output mechanism of the command line: every command that writes checks its outputs
here, before any work."""

from __future__ import annotations

from pathlib import Path

from humi.errors import HumiError


def output_file(out: Path, *inputs: Path | None) -> Path:
    """Check, before any work, that ``out`` can be written as a file: its directory exists
    and is writable, it is not a directory, and it is none of ``inputs`` (writing it would
    destroy the input). Raises :class:`HumiError` naming the problem."""
    _not_an_input(out, inputs)
    if out.is_dir():
        raise HumiError(f"{out} is a directory; name a file to write")
    _writable_parent(out)
    return out


def output_dir(out: Path, *inputs: Path | None) -> Path:
    """As :func:`output_file`, for an output directory (created later if missing)."""
    _not_an_input(out, inputs)
    if out.exists() and not out.is_dir():
        raise HumiError(f"{out} is a file; name a directory to write into")
    _writable_parent(out)
    return out


def _not_an_input(out: Path, inputs: tuple[Path | None, ...]) -> None:
    for src in inputs:
        if src is not None and (out.absolute() == src.absolute() or (
                out.exists() and src.exists() and out.resolve() == src.resolve())):
            raise HumiError(f"the output {out} is the input {src}: writing it would destroy "
                            "the input; choose another output")


def _writable_parent(out: Path) -> None:
    import os

    parent = out.absolute().parent
    if not parent.is_dir():
        above = next((p for p in parent.parents if p.exists()), None)
        if parent.exists() or (above is not None and not above.is_dir()):
            raise HumiError(f"cannot write {out}: {parent if parent.exists() else above} is "
                            "not a directory")
        raise HumiError(f"cannot write {out}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise HumiError(f"cannot write {out}: the directory {parent} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise HumiError(f"cannot write {out}: the file is read-only")
