"""Motion intentions of obstacle vehicles (paper Table I) and their speed targets (paper Table II)."""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Intention(IntEnum):
    """Reaction-based motion intention, paper Table I."""

    STOPPING = 0  # a full stop, to give way or to park
    HESITATING = 1  # decelerates or accelerates to adjust
    NORMAL = 2  # complies with the road context
    AGGRESSIVE = 3  # no sense to negotiate

    @classmethod
    def parse(cls, name: str) -> "Intention":
        try:
            return cls[name.upper()]
        except KeyError:
            raise ValueError(f"unknown intention {name!r}; expected one of {', '.join(i.name for i in cls)}") from None


# speed target as a multiple of v_ref, paper Table II: 0, v_ref/2, v_ref, 3·v_ref/2
SPEED_FACTOR = np.array([0.0, 0.5, 1.0, 1.5])
