"""Answers kept for the last few large frequency grids: every run on a cached plant asks
its responses for the same noise, table and sweep grids."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np


class KeptGrids:
    """The answers for the last `size` grids of at least `smallest` points, read-only, the
    most recently used kept longest. Smaller grids (a tone's few points) are made every
    time: that costs less than looking them up."""

    def __init__(self, size: int, smallest: int = 256) -> None:
        self.size = size
        self.smallest = smallest
        self._answers: OrderedDict[Hashable, np.ndarray] = OrderedDict()

    def get(self, key: Hashable, points: int, make: Callable[[], np.ndarray]) -> np.ndarray:
        if points < self.smallest:
            return make()
        kept = self._answers.pop(key, None)
        if kept is None:
            kept = make()
            kept.flags.writeable = False
        self._answers[key] = kept
        while len(self._answers) > self.size:
            self._answers.popitem(last=False)
        return kept
