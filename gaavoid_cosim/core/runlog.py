"""The per-frame log of one co-simulation run: arrays in memory, CSV on disk.

One row per communication step (frame, h = 1/30 s).  Row ``k`` holds the
time ``t_k``, the plant outputs measured at ``t_k``, and the commands the
controllers computed from them and applied on ``[t_k, t_k + h)``.  The
obstacle positions of row ``k`` are those at ``t_k``.
"""

from __future__ import annotations

import csv
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core.optional import import_optional

#: Scalar columns, in CSV order, with their units.
COLUMNS: dict[str, str] = {
    "t": "s",
    "x": "m",
    "y": "m",
    "psi": "rad",
    "v": "m/s",
    "course": "rad",
    "delta": "rad",
    "v_plan_x": "m/s",  # planner output (GA decision)
    "v_plan_y": "m/s",
    "v_ref_x": "m/s",  # smoothed reference (Eq. 12)
    "v_ref_y": "m/s",
    "v_ref": "m/s",  # |smoothed reference|, the speed controller's set point
    "speed_error": "m/s",  # v_ref - v, the PID input
    "tau_drive": "N.m",  # drive torque per wheel
    "tau_brake": "N.m",  # brake torque per wheel
    "delta_cmd": "rad",
    "kp": "N.m.s/m",
    "ki": "N.m/m",
    "kd": "N.m.s2/m",
    "planner_time": "s",  # wall time of the planner decision
    "planner_fallback": "1",  # 1 when no candidate was feasible
    "planner_source": "1",  # code of the decision's source, see core.planning.DECISION_SOURCES
    "predicted_contact": "s",  # planner's predicted time to contact of its choice (inf: none)
    "steer_brake": "1",  # 1 when the steering brake rule fired
}


def _bare(header: str) -> str:
    """``"v [m/s]"`` -> ``"v"`` (a header without a unit is returned as it is)."""
    name, _, _ = header.partition(" [")
    return name


@dataclass
class RunLog:
    """Per-frame signals of a run.

    Attributes
    ----------
    columns : dict[str, numpy.ndarray]
        One float array of shape (T,) per name in :data:`COLUMNS`.
    obstacle_positions : numpy.ndarray, shape (T, N, 2)
        Obstacle centres per frame, m.
    obstacle_radii : numpy.ndarray, shape (N,)
        Obstacle radii, m.
    """

    columns: dict[str, np.ndarray] = field(default_factory=dict)
    obstacle_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    obstacle_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns.get("t", ()))

    def write_csv(self, path: str | Path) -> Path:
        """Write the scalar columns and the obstacle positions as one CSV file.

        The header row names each column with its unit in brackets, e.g.
        ``t [s]``, ``v [m/s]``; obstacle ``j`` appears as ``obs{j}_x [m]`` and
        ``obs{j}_y [m]``.
        """
        path = Path(path)
        names = [c for c in COLUMNS if c in self.columns]
        n_obs = self.obstacle_positions.shape[1] if self.obstacle_positions.ndim == 3 else 0
        header = [f"{c} [{COLUMNS[c]}]" for c in names]
        header += [f"obs{j}_{a} [m]" for j in range(n_obs) for a in "xy"]
        blocks = [np.column_stack([self.columns[c] for c in names])] if names else []
        if n_obs and len(self):
            blocks.append(self.obstacle_positions.reshape(len(self), 2 * n_obs))
        table = np.hstack(blocks) if blocks else np.zeros((0, 0))
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            writer.writerows(table.tolist())
        return path

    def to_pandas(self) -> Any:
        """The log as a ``pandas.DataFrame``: one row per frame, the CSV's columns.

        The scalar columns keep their bare names (``t``, ``v``, ...; units as in
        :data:`COLUMNS`: s, m, m/s, rad, N.m); obstacle ``j`` gives ``obs{j}_x`` and
        ``obs{j}_y`` (m), as in the CSV.  The frame time ``t`` (s) is a column,
        the index is the frame number.  Needs pandas (extra ``pandas``).

        Raises
        ------
        ImportError
            pandas is not installed (the message names the extra).
        """
        pd = import_optional("pandas", extra="pandas", feature="RunLog.to_pandas()")
        data: dict[str, np.ndarray] = {c: self.columns[c] for c in COLUMNS if c in self.columns}
        n_obs = self.obstacle_positions.shape[1] if self.obstacle_positions.ndim == 3 else 0
        for j in range(n_obs if len(self) else 0):
            data[f"obs{j}_x"] = self.obstacle_positions[:, j, 0]
            data[f"obs{j}_y"] = self.obstacle_positions[:, j, 1]
        frame = pd.DataFrame(data)
        frame.index.name = "frame"
        return frame

    @classmethod
    def read_csv(cls, path: str | Path, obstacle_radii: np.ndarray | None = None) -> RunLog:
        """Read a log written by :meth:`write_csv`."""
        path = Path(path)
        with path.open(newline="") as fh:
            header = [_bare(name) for name in next(csv.reader(fh))]
        with warnings.catch_warnings():  # a log with no row (a fault at reset) is valid
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        data = data.reshape(-1, len(header))
        columns = {c: data[:, i] for i, c in enumerate(header) if not c.startswith("obs")}
        obs_idx = [i for i, c in enumerate(header) if c.startswith("obs")]
        positions = data[:, obs_idx].reshape(len(data), len(obs_idx) // 2, 2)
        radii = np.zeros(positions.shape[1]) if obstacle_radii is None else obstacle_radii
        return cls(columns, positions, np.asarray(radii, dtype=float))
