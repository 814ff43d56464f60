"""Progress reports for the long loops that stay readable in log files.

Demo generation, counterpart replay, training and evaluation report their progress on
``sys.stderr`` (looked up when a report starts, so a rule script that points stderr at its
log file gets the report there):

* on a terminal, a tqdm bar redrawn in place;
* anywhere else (the workflow's rule scripts write stderr to the job's log file), plain
  newline-terminated lines in tqdm's meter format -- one when the loop starts, then at
  most one every ``ECTLAB_PROGRESS_INTERVAL`` seconds (default 30), and one at the end --
  so a log holds no carriage-return redraws.

``ECTLAB_PROGRESS=0`` (or ``false``, ``no``, ``off``) turns every report off. Reports only
read counters and the clock: they draw no random numbers and change no results or files.
"""
from __future__ import annotations

import os
import sys
import time
from typing import IO, Iterable, Iterator, TypeVar

T = TypeVar("T")

ENV_VAR = "ECTLAB_PROGRESS"
INTERVAL_VAR = "ECTLAB_PROGRESS_INTERVAL"
DEFAULT_INTERVAL = 30.0          # s between plain lines when stderr is not a terminal
_OFF = ("0", "false", "no", "off")


def enabled() -> bool:
    """False when ``ECTLAB_PROGRESS`` is ``0`` / ``false`` / ``no`` / ``off`` (any case)."""
    return os.environ.get(ENV_VAR, "1").strip().lower() not in _OFF


def plain_interval() -> float:
    """Seconds between plain progress lines: ``ECTLAB_PROGRESS_INTERVAL`` or 30."""
    raw = os.environ.get(INTERVAL_VAR)
    if raw is None or not raw.strip():
        return DEFAULT_INTERVAL
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{INTERVAL_VAR}={raw!r} is not a number of seconds") from None
    if not value >= 0:
        raise ValueError(f"{INTERVAL_VAR}={raw!r} must be >= 0 seconds")
    return value


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """A progress report over ``total`` units (None: unknown), counted from ``initial``.

    ``file``: the stream (default: ``sys.stderr`` now). ``tty``: force the terminal bar
    (True) or plain lines (False); default: whether ``file`` is a terminal.
    ``mininterval``: seconds between plain lines (default :func:`plain_interval`).
    ``enable``: False writes nothing (default :func:`enabled`). Use as a context manager
    or call :meth:`close`; :meth:`wrap` counts the items of an iterable.
    """

    def __init__(self, desc: str, total: int | None = None, *, initial: int = 0, unit: str = "it",
                 file: IO[str] | None = None, tty: bool | None = None, mininterval: float | None = None,
                 enable: bool | None = None):
        self.desc, self.total, self.unit = str(desc), (None if total is None else int(total)), unit
        self.n = self._initial = int(initial)
        self.postfix = ""
        self.closed = False
        self.on = enabled() if enable is None else bool(enable)
        self._bar = None
        if not self.on:
            return
        self.file = sys.stderr if file is None else file
        self.tty = _isatty(self.file) if tty is None else bool(tty)
        self.mininterval = plain_interval() if mininterval is None else float(mininterval)
        self._t0 = self._last = time.monotonic()
        if self.tty:
            from tqdm import tqdm
            self._bar = tqdm(total=self.total, desc=self.desc, initial=self.n, unit=unit, file=self.file,
                             dynamic_ncols=True, leave=True)
        else:
            self._printed = None
            self._line()

    # ------------------------------------------------------------------ plain lines
    def _line(self) -> None:
        from tqdm import tqdm
        now = time.monotonic()
        text = tqdm.format_meter(self.n, self.total, now - self._t0, prefix=self.desc, ascii=True,
                                 unit=self.unit, postfix=self.postfix or None, initial=self._initial)
        self.file.write(text.replace("\r", "") + "\n")
        self.file.flush()
        self._last, self._printed = now, self.n

    # ------------------------------------------------------------------ updates
    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done."""
        self.n += int(n)
        if not self.on or self.closed:
            return
        if self._bar is not None:
            self._bar.update(int(n))
        elif time.monotonic() - self._last >= self.mininterval:
            self._line()

    def update_to(self, n: int) -> None:
        """Set the count of units done to ``n`` (e.g. from a ``progress(done, total)`` callback)."""
        self.update(int(n) - self.n)

    def set_postfix(self, text: str) -> None:
        """Text shown after the meter (e.g. ``"loss=0.0123"``), from the next report on."""
        self.postfix = str(text)
        if self._bar is not None and not self.closed:
            self._bar.set_postfix_str(self.postfix, refresh=False)

    def wrap(self, iterable: Iterable[T]) -> Iterator[T]:
        """Yield the items of ``iterable`` unchanged, counting one unit per item consumed."""
        for item in iterable:
            yield item
            self.update(1)

    def close(self) -> None:
        """Final report (a plain line unless the count is unchanged since the last one)."""
        if self.closed:
            return
        self.closed = True
        if not self.on:
            return
        if self._bar is not None:
            self._bar.close()
        elif self._printed != self.n:
            self._line()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress(iterable: Iterable[T], desc: str, total: int | None = None, **kw) -> Iterator[T]:
    """Yield the items of ``iterable`` unchanged while reporting progress (:class:`Progress`;
    ``total`` defaults to ``len(iterable)`` where it has one). The report closes when the
    iteration ends or the generator is closed."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    with Progress(desc, total, **kw) as bar:
        yield from bar.wrap(iterable)
