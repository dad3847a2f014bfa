"""The one output mechanism of the command line: every command that writes checks its outputs
here, before any work.

An output's missing parent folders are made (``mkdir -p``, as every command-line tool does);
what is refused is only what is really wrong, each with one line that names the path:

* an output that is one of the command's inputs, or inside one (writing it would change or
  destroy the input);
* a file where a folder is needed, or a folder where a file is needed (also a file standing
  where a parent folder would go);
* a non-empty folder where the command writes a new one (``fresh``);
* a place that cannot be written, with the reason (read-only folder or file).

Folders made here and still empty when the command fails are removed again
(:func:`settle_made_folders`, which :func:`humi.cli.main.main` calls at the end of every
command), so a
refused or failed command leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from humi.errors import OutputError

_made: list[Path] = []
"""The folders this process made for outputs, in the order made."""


def output_file(out: Path, *inputs: Path | None, force: bool = False) -> Path:
    """Check, before any work, that ``out`` can be written as a file, and make its missing
    parent folders: it is not a directory, none of ``inputs`` and inside none of them, its
    folder is writable, and it does not exist yet unless ``force`` (the command's
    ``--force``, :func:`add_force`). Raises :class:`HumiError` naming the problem."""
    _not_an_input(out, inputs)
    if out.is_dir():
        raise OutputError(f"{out} is a directory; name a file to write")
    if out.exists() and not force:
        raise OutputError(f"{out} exists; humi replaces a file only when asked: pass --force, "
                        "or choose another name")
    _make_parent(out)
    if out.exists() and not os.access(out, os.W_OK):
        raise OutputError(f"cannot write {out}: the file is read-only")
    return out


def add_force(p) -> None:
    """``--force`` on a command (or an argument group) that writes files."""
    p.add_argument("--force", action="store_true",
                   help="replace output files that exist (never done otherwise)")


def output_dir(out: Path, *inputs: Path | None, fresh: str | None = None) -> Path:
    """As :func:`output_file`, for an output folder (made later, by the command, if missing;
    its missing parents are made here). ``fresh``: the command writes a new folder (what it
    writes, for the message), so an existing non-empty one is refused rather than mixed
    into or overwritten."""
    _not_an_input(out, inputs)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} is a file; name a directory to write into")
    if fresh and out.is_dir() and any(out.iterdir()):
        raise OutputError(f"{out} is not empty: {fresh} goes into a new folder (nothing there "
                        "is replaced); choose another, or empty it")
    _make_parent(out)
    return out


def settle_made_folders(succeeded: bool) -> None:
    """The end of a command: after a failure, remove the folders :func:`output_file` and
    :func:`output_dir` made that are still empty (newest first); after a success keep them."""
    if succeeded:
        _made.clear()
    while _made:
        folder = _made.pop()
        with contextlib.suppress(OSError):  # not empty (something was written), or gone
            folder.rmdir()


def _not_an_input(out: Path, inputs: tuple[Path | None, ...]) -> None:
    target = out.resolve()
    for src in inputs:
        if src is None:
            continue
        source = src.resolve()
        if target == source:
            raise OutputError(f"the output {out} is the input {src}: writing it would destroy "
                            "the input; choose another output")
        if source.is_dir() and target.is_relative_to(source):
            raise OutputError(f"the output {out} is inside the input {src}: writing it would "
                            "change the input; choose an output outside it")


def _probe(out: Path, folder: Path) -> None:
    """Create and remove a file in ``folder``: permissions say yes to root everywhere, and
    some file systems (/proc, a read-only mount) refuse new files all the same."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write {out}: the directory {folder} takes no new file "
                        f"({exc.strerror or exc})") from None


def _make_parent(out: Path) -> None:
    """Make ``out``'s missing parent folders, after checking that the nearest existing one is
    a writable folder."""
    parent = out.absolute().parent
    existing = next(p for p in (parent, *parent.parents) if p.exists())
    if not existing.is_dir():
        raise OutputError(f"cannot write {out}: {existing} is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {out}: the directory {existing} is not writable")
    missing = [p for p in (parent, *parent.parents) if p != existing
               and p.is_relative_to(existing)][::-1]
    if not missing:
        _probe(out, existing)
    for folder in missing:
        try:
            folder.mkdir()
        except OSError as exc:
            raise OutputError(f"cannot write {out}: cannot make the directory {folder} "
                            f"({exc.strerror or exc})") from None
        _made.append(folder)
