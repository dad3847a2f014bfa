"""Command-line options generated from a config dataclass, so that each default is written
once, in the library, and its attribute docstring is the option's help (mjlab builds its
CLI from its config the same way, with tyro).

:func:`add_config_arguments` adds ``--field-name`` for every field, typed by its
annotation: ``int``, ``float`` (finite), ``str``, ``Path``, a ``Literal`` (choices),
``tuple[int, ...]`` (one or more values), ``X | None`` (``X``, default None) and ``bool``
(``--flag`` when it defaults to False, ``--flag/--no-flag`` when True). A field's
``metadata["parse"]`` replaces the type's parser (e.g. ``humi.parsers.positive_int``),
``metadata["append"]`` makes a tuple field a repeatable option; a field without a default
is a required option. :func:`config_from_args` builds the config back.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import itertools
import textwrap
import types
import typing
from pathlib import Path

from humi.parsers import finite_float

__all__ = ["add_config_arguments", "config_from_args", "field_docs"]


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass and its dataclass bases, one line each."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in itertools.pairwise(body):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, *,
                         skip: tuple[str, ...] = (), only: tuple[str, ...] | None = None,
                         prefix: str = "",
                         metavars: dict[str, str] | None = None,
                         helps: dict[str, str] | None = None,
                         aliases: dict[str, tuple[str, ...]] | None = None,
                         required: tuple[str, ...] = ()) -> None:
    """``--<prefix><field>`` for each init field of ``cls`` not in ``skip`` (and in ``only``,
    when given); ``helps``
    replaces a docstring where the command line says it better, ``aliases`` adds other
    spellings of an option (kept from earlier versions); ``required`` makes options of
    fields with a default required on the command line."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if not f.init or f.name in skip or (only is not None and f.name not in only):
            continue
        dest = prefix + f.name
        flag = "--" + dest.replace("_", "-")
        default = _default(f)
        text = (helps or {}).get(f.name, docs.get(f.name, ""))
        kind = _kind(hints[f.name], f, default)
        if default is dataclasses.MISSING or f.name in required:
            kind["required"] = True
        elif default is None or kind.get("action") == "append":
            kind["default"] = None  # None: the docstring says what it means; append: unset
        elif kind.get("action") != "store_true":
            shown = ", ".join(map(str, default)) if isinstance(default, tuple) else default
            text = f"{text} (default {shown})" if text else f"default {shown}"
            kind["default"] = default
        else:
            kind["default"] = False
        if metavars and f.name in metavars:
            kind["metavar"] = metavars[f.name]
        names = (flag, *(aliases or {}).get(f.name, ()))
        parser.add_argument(*names, dest=dest, help=text.replace("%", "%%") or None, **kind)


def config_from_args(cls: type, args: argparse.Namespace, prefix: str = "",
                     only: tuple[str, ...] | None = None, **values):
    """``cls`` from the options :func:`add_config_arguments` added (list values become
    tuples; ``only`` as given to it); ``values`` fill or override fields."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        dest = prefix + f.name
        if only is not None and f.name not in only:
            continue
        if f.init and f.name not in values and hasattr(args, dest):
            value = getattr(args, dest)
            if value is None and f.metadata.get("append"):
                continue  # never given: the field's default
            kwargs[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**kwargs, **values)


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _kind(hint, f: dataclasses.Field, default) -> dict:
    """argparse keywords for a field of type ``hint``."""
    parse = f.metadata.get("parse")
    optional = False
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"{f.name}: only X | None unions have an option")
        hint, optional = args[0], True
    origin = typing.get_origin(hint)
    if f.metadata.get("append"):  # a repeatable option gathering one value each time
        item = typing.get_args(hint)[0] if origin is tuple else hint
        return {"action": "append", "type": parse or _parser(item, f.name)}
    if parse is not None:
        return {"type": parse}
    if hint is bool and not optional:
        return ({"action": argparse.BooleanOptionalAction} if default is True
                else {"action": "store_true"})
    if origin is typing.Literal:
        return {"choices": list(typing.get_args(hint)), "type": str}
    if origin is tuple:
        return {"nargs": "+", "type": _parser(typing.get_args(hint)[0], f.name)}
    return {"type": _parser(hint, f.name)}


def _parser(hint, name: str):
    if hint is int:
        return int
    if hint is float:
        return finite_float
    if hint is str:
        return str
    if hint is Path:
        return Path
    raise TypeError(f"{name}: no command-line option for a field of type {hint!r}")
