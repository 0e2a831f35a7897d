"""Ctrl-C during training: the iteration in progress finishes, ``latest.pt`` is written, then the run stops.

A KeyboardInterrupt raised wherever Python happens to be would stop a run in the middle of an iteration: the
trainer's parameters half updated, its optimizer states one step ahead of them, nothing checkpointed since the
last ``checkpoint_every``. Inside :func:`deferred_interrupt` the first Ctrl-C (SIGINT) only sets
:attr:`InterruptRequest.requested` and says so on stderr; the training loop
(:func:`learning.runs.mappo_stage.run_mappo_stage`) looks at it after each iteration, writes ``latest.pt`` from the
consistent state there and raises KeyboardInterrupt itself, so that the rerun resumes from that iteration. A
second Ctrl-C raises KeyboardInterrupt at once (for an iteration that takes too long, e.g. a held-out
evaluation), and the run resumes from the last checkpoint written before it. Signals reach only the main thread:
elsewhere (a Ray worker's task thread) the block defers nothing and Ctrl-C acts as Python's default.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class InterruptRequest:
    """Whether a Ctrl-C asked the run to stop at the next safe point."""

    def __init__(self) -> None:
        self.requested = False

    def handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\ninterrupt: finishing this iteration to write latest.pt; Ctrl-C again to stop at once",
              file=sys.stderr)


@contextmanager
def deferred_interrupt() -> Iterator[InterruptRequest]:
    """SIGINT deferred to the caller's safe points while the block runs (module doc); the previous handler after."""
    request = InterruptRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = signal.signal(signal.SIGINT, request.handle)
    try:
        yield request
    finally:
        signal.signal(signal.SIGINT, previous)
