"""SIGINT, SIGTERM and SIGHUP end a command the same way: the exception unwinds through ``finally``
blocks (the drive is brought down, the log flushed, the meta written) and the process exits
128 + the signal number (130, 143, 129).

After the first signal, further signals are noted but raise nothing, so the bring-down that the
first one started always completes.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class Terminated(KeyboardInterrupt):
    """The process got SIGTERM or SIGHUP (a KeyboardInterrupt, so code that cleans up on Ctrl-C does here too)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(self.name)


def exit_status(exc: BaseException) -> int:
    """128 + signal number: 130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else int(signal.SIGINT))


@contextmanager
def handle_termination() -> Iterator[None]:
    """Within the block the first SIGINT/SIGTERM/SIGHUP raises; the handlers are restored after it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return
    fired: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        fired.append(signum)
        if len(fired) > 1:
            return  # a bring-down is under way: let it finish
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signum)

    previous = {s: signal.signal(s, handler) for s in _SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
