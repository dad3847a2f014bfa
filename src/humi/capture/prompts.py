"""Per-episode language prompts: ``--prompt TEXT`` or ``--prompt-file FILE``.

A prompt is the episode's task in words ("pick up the ring"); it is the episode's label in
the session (``episodes.jsonl``'s ``start`` event), the high-level dataset's per-episode
``prompt`` and each motion file's ``prompt``. With a file of N lines, episode k (counted from
1 in the session) takes line ((k - 1) mod N) + 1: the file wraps, so a list of five tasks
cycles through a long session. Blank lines are skipped. A prompt holding a control
character (a NUL, an escape) is refused with its line: it is no task in words, and it would
travel unseen into every dataset.
"""

from __future__ import annotations

from pathlib import Path

from humi.errors import ConfigError, InputError


class Prompts:
    """The prompt of each episode of a session."""

    def __init__(self, lines: list[str]) -> None:
        self.lines = [line.strip() for line in lines if line.strip()]

    @staticmethod
    def check(text: str, where: str) -> str:
        """``text`` if it holds no control character (tabs aside), else :class:`HumiError`."""
        bad = next((c for c in text if (ord(c) < 32 and c != "\t") or 127 <= ord(c) < 160),
                   None)
        if bad is not None:
            raise InputError(f"{where}: the prompt holds the control character {bad!r} "
                            f"(at {text.index(bad)}); write the task in words")
        return text

    @classmethod
    def from_args(cls, text: str | None, file: Path | None) -> Prompts:
        """``--prompt`` (one prompt for every episode) or ``--prompt-file`` (one a line)."""
        if text is not None and file is not None:
            raise ConfigError("--prompt and --prompt-file: give one")
        if file is None:
            return cls([cls.check(text, "--prompt")] if text else [])
        try:
            lines = Path(file).read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--prompt-file {file}: {exc}") from None
        for number, line in enumerate(lines, start=1):
            cls.check(line, f"--prompt-file {file} line {number}")
        prompts = cls(lines)
        if not prompts.lines:
            raise ConfigError(f"--prompt-file {file}: no prompt in it (one a line)")
        return prompts

    def for_episode(self, number: int) -> str:
        """Episode ``number``'s prompt (1-based); empty without prompts."""
        if not self.lines:
            return ""
        return self.lines[(number - 1) % len(self.lines)]
