"""Where the browser preview serves: written once, here, for ``humi preview``, ``humi demo``
and :class:`humi.preview.app.PreviewApp` (importing this loads nothing beyond the standard
library)."""

from __future__ import annotations

from dataclasses import dataclass, field

from humi.parsers import tcp_port

__all__ = ["ServeConfig"]


@dataclass
class ServeConfig:
    port: int = field(default=8080, metadata={"parse": tcp_port})
    """The preview's port (0: any free one)."""
    host: str = "127.0.0.1"
    """Address to serve on (0.0.0.0 to reach it from another device)."""
