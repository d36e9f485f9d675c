"""A one-line progress bar on stderr, shared by the long-running commands."""

from __future__ import annotations

import sys


class ProgressBar:
    """``label [#####.....] done/total unit`` on stderr, redrawn in place.

    Args:
        label: text in front of the bar.
        total: the value ``done`` reaches at the end (> 0, else a full bar).
        enabled: False draws nothing (e.g. for ``--no-progress``).
        unit: printed after the counts (``"s"``, ``"runs"``).
        fmt: format of ``done`` and ``total`` (e.g. ``"{:.1f}"``).
        width: characters of the bar.
    """

    def __init__(
        self,
        label: str,
        total: float,
        enabled: bool,
        *,
        unit: str = "",
        fmt: str = "{:g}",
        width: int = 40,
    ):
        self._label, self._total, self._enabled = label, total, enabled
        self._unit, self._fmt, self._width = unit, fmt, width

    def update(self, done: float) -> None:
        if not self._enabled:
            return
        filled = (
            round(self._width * done / self._total) if self._total > 0 else self._width
        )
        bar = "#" * filled + "." * (self._width - filled)
        counts = f"{self._fmt.format(done)}/{self._fmt.format(self._total)}"
        sys.stderr.write(f"\r{self._label} [{bar}] {counts} {self._unit}".rstrip())
        sys.stderr.flush()

    def close(self) -> None:
        if self._enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
