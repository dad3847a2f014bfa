"""The browser IK preview (viser): :class:`humi.preview.app.PreviewApp`, its options in
:mod:`humi.preview.config` (which imports without mink or viser)."""
