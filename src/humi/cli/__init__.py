"""The ``humi`` command line, kept apart from the library (as mjlab keeps its ``scripts/``): one
module per command group, each building its subcommands' options from the library's config
dataclasses. The library never imports this package."""

from humi.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
