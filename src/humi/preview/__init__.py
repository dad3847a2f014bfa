"""The browser IK preview (viser)."""

from humi.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "PreviewApp": "app",
})
