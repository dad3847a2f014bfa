"""The browser IK preview (viser)."""

from humi.preview.app import PreviewApp

__all__ = ["PreviewApp"]
