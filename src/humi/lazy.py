"""The one convention for a package's ``__init__``: its public names, each loaded from its
module on first use (PEP 562), so that importing a package never pulls a dependency that
only some of its modules need (torch, mink, viser, zarr...).

In a package's ``__init__``::

    __getattr__, __all__ = lazy_exports(__name__, {"Name": "module", ...})
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, table: dict[str, str]
                 ) -> tuple[Callable[[str], object], list[str]]:
    """The package's ``__getattr__`` (``name`` from ``package.table[name]``) and
    ``__all__``."""

    def __getattr__(name: str) -> object:  # noqa: N807 (the module hook's own name)
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    return __getattr__, sorted(table)
