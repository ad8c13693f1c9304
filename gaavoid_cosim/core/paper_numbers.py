"""Every number the project quotes from the paper, once, with where it stands.

Kim, Kim and Jo, *Genetic Algorithm based Obstacle Avoidance for 4-Wheeled
Robot*.  Its tables are in section 3 (Experiments); the three claims are in
the abstract.  The transcription this project works from carries no page
numbers, so each number is located by its table (or the abstract, or the
paragraph of section 3) in :data:`SOURCES`; ``page`` is None there until a
paginated copy is checked.

Everything that compares with the paper (the fidelity study, the paper's
report, the sweeps' tests) imports these names; nothing else types the
paper's values.  The module sits in ``core`` so that every layer can import
it; it imports nothing of the package.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "ABSTRACT_ALPHA_GROWTH",
    "ABSTRACT_PERIOD_CHANGE",
    "ABSTRACT_PID_CHANGE",
    "RUNS_PER_CELL",
    "SOURCES",
    "TABLE1",
    "TABLE2",
    "TABLE3",
    "TABLE3_PERIODS",
    "TABLE4",
    "TABLE5",
    "TABLE5_PID_CHANGE",
    "Source",
    "source",
]


@dataclass(frozen=True)
class Source:
    """Where a number stands in the paper.

    Attributes
    ----------
    place : str
        ``"Table 3"``, ``"Abstract"`` or the paragraph (``"§3, text under Table 3"``).
    section : str
        The paper's section.
    page : int or None
        The page; None: the transcription the project reads has no page numbers.
    """

    place: str
    section: str
    page: int | None = None

    def text(self) -> str:
        """``"Table 3 (3. Experiments)"``, with ``", p. N"`` when the page is known."""
        page = f", p. {self.page}" if self.page is not None else ""
        return f"{self.place} ({self.section}{page})"


_EXPERIMENTS = "3. Experiments"

#: Table 1, parameters of the robot: maximum speed (m/s), maximum angular velocity of the
#: steering (rad/s), mass (kg), size (m x m).
TABLE1: dict[str, float | tuple[float, float]] = {
    "v_max": 3.5,
    "w_max": math.pi / 2,
    "mass": 38.0,
    "size": (0.8, 0.8),
}

#: Table 2, the fitness weight sets: set number -> (alpha, beta, gamma).
TABLE2: dict[int, tuple[float, float, float]] = {
    1: (0.3, 0.7, 0.0),
    2: (0.5, 0.5, 0.0),
    3: (0.7, 0.3, 0.0),
    4: (0.225, 0.625, 0.15),
    5: (0.425, 0.425, 0.15),
    6: (0.625, 0.225, 0.15),
}

#: Table 3: (period M in frames, set) -> (control error (Eq. 10 ratio), travel time s,
#: collisions per run), each the mean of :data:`RUNS_PER_CELL` runs.
TABLE3: dict[tuple[int, int], tuple[float, float, float]] = {
    (5, 1): (0.162112, 14.9577, 2.0),
    (5, 2): (0.190858, 16.06577, 2.6),
    (5, 3): (0.147255, 17.25478, 1.4),
    (5, 4): (0.140882, 16.23653, 1.8),
    (5, 5): (0.17074, 17.97266, 1.2),
    (5, 6): (0.179045, 22.78789, 1.2),
    (10, 1): (0.157811, 10.98864, 0.4),
    (10, 2): (0.129879, 13.92514, 0.6),
    (10, 3): (0.148420, 15.76225, 2.2),
    (10, 4): (0.17398, 15.3909, 1.6),
    (10, 5): (0.111902, 16.31062, 0.8),
    (10, 6): (0.210888, 20.81502, 2.6),
    (15, 1): (0.143786, 9.6153, 0.2),
    (15, 2): (0.132887, 10.83767, 0.6),
    (15, 3): (0.148263, 15.18906, 1.8),
    (15, 4): (0.192443, 14.17479, 0.6),
    (15, 5): (0.134359, 15.85427, 1.0),
    (15, 6): (0.127579, 18.11844, 0.8),
    (30, 1): (0.141737, 8.943877, 0.4),
    (30, 2): (0.169434, 10.29256, 1.4),
    (30, 3): (0.110606, 13.36603, 2.2),
    (30, 4): (0.134479, 13.94875, 1.0),
    (30, 5): (0.110192, 15.07059, 2.0),
    (30, 6): (0.117533, 19.04097, 2.0),
    (50, 1): (0.116489, 8.960921, 0.4),
    (50, 2): (0.128591, 10.31191, 0.2),
    (50, 3): (0.110706, 14.24613, 3.2),
    (50, 4): (0.117635, 12.34133, 0.8),
    (50, 5): (0.13614, 15.19542, 2.6),
    (50, 6): (0.08479, 17.69625, 1.2),
}

#: The periods of Table 3, in frames.
TABLE3_PERIODS: tuple[int, ...] = (5, 10, 15, 30, 50)

#: Runs averaged in one Table 3 cell (text under Table 3: "a total of five experiments").
RUNS_PER_CELL = 5

#: Table 4, the initial (and fixed) PID gains of the speed loop.
TABLE4: dict[str, float] = {"kp": 20.0, "ki": 0.8, "kd": 8.0}

#: Table 5: control error with the fixed Table 4 gains and with the self-tuning PID.
TABLE5: dict[str, float] = {"fixed": 0.35569, "adaptive": 0.29003}

#: Table 5 as a relative change, adaptive vs fixed (-18.5 %; derived, not printed).
TABLE5_PID_CHANGE = TABLE5["adaptive"] / TABLE5["fixed"] - 1.0

#: The abstract: "a 29.9 % decrease in control error" from the smallest to the largest period.
ABSTRACT_PERIOD_CHANGE = -0.299
#: The abstract: travel time "averagely increase 9.54 % at every alpha 0.1".
ABSTRACT_ALPHA_GROWTH = 0.0954
#: The abstract: "a 13.6 % decrease in control error" with the proposed PID (Table 5 says 18.5 %).
ABSTRACT_PID_CHANGE = -0.136

#: Where each name of this module stands in the paper.
SOURCES: dict[str, Source] = {
    "TABLE1": Source("Table 1", _EXPERIMENTS),
    "TABLE2": Source("Table 2", _EXPERIMENTS),
    "TABLE3": Source("Table 3", _EXPERIMENTS),
    "TABLE3_PERIODS": Source("Table 3", _EXPERIMENTS),
    "RUNS_PER_CELL": Source("§3, text under Table 3", _EXPERIMENTS),
    "TABLE4": Source("Table 4", _EXPERIMENTS),
    "TABLE5": Source("Table 5", _EXPERIMENTS),
    "TABLE5_PID_CHANGE": Source("Table 5 (derived)", _EXPERIMENTS),
    "ABSTRACT_PERIOD_CHANGE": Source("Abstract", "Abstract"),
    "ABSTRACT_ALPHA_GROWTH": Source("Abstract", "Abstract"),
    "ABSTRACT_PID_CHANGE": Source("Abstract", "Abstract"),
}


def source(name: str) -> Source:
    """Where the number ``name`` (a name of this module) stands in the paper.

    Raises
    ------
    KeyError
        ``name`` is not one of this module's numbers (the message lists them).
    """
    try:
        return SOURCES[name]
    except KeyError:
        raise KeyError(f"{name!r} is not a paper number; known: {sorted(SOURCES)}") from None
