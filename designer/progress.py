"""Progress on stderr for the commands that take more than a moment: a tqdm bar over named
steps, drawn only when stderr is a terminal (never into a pipe, a file or a test's capture).

A step can take minutes (the closed-loop checks at a high loop rate simulate at that rate in
Python), so a ticker thread redraws the bar every half second: the elapsed time and the name
of the running step stay current between two steps.

Bars only: the checks' bar is :func:`designer.analysis.runner.run_checks`.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")

TICK = 0.5  # s between redraws while one step runs


def wanted(quiet: bool = False) -> bool:
    """A bar is drawn when stderr is a terminal and the user did not ask for quiet."""
    isatty = getattr(sys.stderr, "isatty", None)
    return not quiet and bool(isatty and isatty())


class Steps:
    """``with Steps(n, "checks", enabled) as s: s.start("observer") ...``: a bar of ``n``
    steps; ``start`` counts the previous step as done and names the next one."""

    def __init__(self, total: int, desc: str, enabled: bool, unit: str = "step") -> None:
        self.enabled = enabled
        self._started = 0
        self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                         disable=not enabled, dynamic_ncols=True,
                         bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| {elapsed}{postfix}")
        self._stop = threading.Event()
        self._ticker = None
        if enabled:
            self._ticker = threading.Thread(target=self._tick, name="designer-progress",
                                            daemon=True)
            self._ticker.start()

    def _tick(self) -> None:
        while not self._stop.wait(TICK):
            self._bar.refresh()

    def start(self, name: str) -> None:
        if self._started:
            self._bar.update(1)
        self._started += 1
        self._bar.set_postfix_str(name, refresh=True)

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
        self._bar.close()

    def __enter__(self) -> Steps:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def steps(items: Iterable[T], total: int, desc: str, enabled: bool,
          name: Callable[[T], str] = str) -> Iterator[T]:
    """``items`` one by one, each a named step of a :class:`Steps` bar."""
    with Steps(total, desc, enabled) as bar:
        for item in items:
            bar.start(name(item))
            yield item
