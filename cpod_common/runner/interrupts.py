"""Ctrl-C during in-process trials, never lost.

Python raises KeyboardInterrupt wherever the main thread is when SIGINT lands. When that is a ``__del__`` (an
object being collected: numpy's NpzFile, a zip file) the exception is printed as "Exception ignored in ..." and
dropped, and a run of many trials would go on to its end as if no one had asked it to stop.
:class:`StopRequests` remembers every SIGINT, so the loop that runs the trials stops between two of them
(:meth:`StopRequests.check`) even when the KeyboardInterrupt itself was swallowed.
"""

from __future__ import annotations

import signal
import threading


class StopRequests:
    """A context: while it is open (in the main thread, with Python's own SIGINT handler in place), SIGINT
    raises KeyboardInterrupt as always and is remembered; :meth:`check` raises it again if one came."""

    def __init__(self):
        self.seen = False
        self._old = None

    def __enter__(self) -> "StopRequests":
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._old = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def _on_sigint(self, signum, frame):
        self.seen = True
        raise KeyboardInterrupt

    def check(self) -> None:
        """KeyboardInterrupt if a SIGINT came while this was open, whether or not its first one got through."""
        if self.seen:
            raise KeyboardInterrupt

    def __exit__(self, *exc) -> bool:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None
        return False
