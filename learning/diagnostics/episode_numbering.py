"""Which episode each environment of a batch is running, for probes that record per episode.

A batched rollout (:func:`hybrid_transport.evaluation.episodes.run_episodes` and the probes' own loops) resets an
environment as soon as its episode ends, so one environment runs many episodes. Episodes are numbered in the order
they start: :meth:`EpisodeNumbering.start` numbers a batch's first episodes ``next, ..., next + N - 1`` (numbering
continues across batches, so that numbers stay unique over several objects), and every end hands the ending
environment the next number. ``ended`` lists the episodes in the order they ended (``run_episodes`` keeps the first
of them), ``step`` is each environment's control step within its current episode.
"""

from __future__ import annotations

import numpy as np


class EpisodeNumbering:
    """Episode numbers per environment (module doc)."""

    def __init__(self) -> None:
        self.current = np.zeros(0, dtype=np.int64)  #: (N,) the episode each environment is running
        self.step = np.zeros(0, dtype=np.int64)  #: (N,) control steps into that episode
        self.ended: list[int] = []  #: episodes in the order they ended
        self._next = 0

    def start(self, num_envs: int) -> np.ndarray:
        """A batch's first episodes, one per environment (after a reset of all of them); their numbers."""
        self.current = np.arange(self._next, self._next + num_envs, dtype=np.int64)
        self.step = np.zeros(num_envs, dtype=np.int64)
        self._next += num_envs
        return self.current.copy()

    def advance(self, done: np.ndarray) -> list[tuple[int, int, int]]:
        """One control step: every environment's step counts on, and those ``done`` start a new episode.

        Returns ``(environment, ended episode, new episode)`` for each of them, in environment order."""
        self.step += 1
        changes = []
        for k in np.flatnonzero(done):
            ended = int(self.current[k])
            self.ended.append(ended)
            self.current[k], self.step[k] = self._next, 0
            changes.append((int(k), ended, self._next))
            self._next += 1
        return changes
