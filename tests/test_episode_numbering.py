"""Episode numbering of a batched rollout: numbers in the order episodes start, unique across batches."""

from __future__ import annotations

import numpy as np

from learning.diagnostics.episode_numbering import EpisodeNumbering


def test_episodes_are_numbered_in_the_order_they_start_and_listed_in_the_order_they_end():
    numbering = EpisodeNumbering()
    assert numbering.start(3).tolist() == [0, 1, 2]
    assert numbering.advance(np.array([False, False, False])) == []
    assert numbering.step.tolist() == [1, 1, 1]
    # environments 2 and 0 end at the same step: they start episodes 3 and 4, in environment order
    assert numbering.advance(np.array([True, False, True])) == [(0, 0, 3), (2, 2, 4)]
    assert numbering.current.tolist() == [3, 1, 4] and numbering.step.tolist() == [0, 2, 0]
    assert numbering.advance(np.array([False, True, False])) == [(1, 1, 5)]
    assert numbering.ended == [0, 2, 1]
    # a second batch (another object) continues the numbers
    assert numbering.start(2).tolist() == [6, 7]
    assert numbering.step.tolist() == [0, 0] and numbering.ended == [0, 2, 1]
