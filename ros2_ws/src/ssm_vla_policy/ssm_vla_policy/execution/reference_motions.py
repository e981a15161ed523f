"""Reference motions for tests and benchmarks: a tool path, and the ee_delta chunks a 4 Hz policy
following it would send."""

from __future__ import annotations

import numpy as np

SIDE_M, LEG_S = 0.06, 1.5
PERIOD_S, HORIZON, REPLAN_S = 0.1, 10, 0.25  # a policy at 4 Hz sending 1 s chunks of 10 steps
GRIPPER_OPENING = 0.03


def square(t: float, start: np.ndarray) -> np.ndarray:
    """A horizontal 6 cm square from `start`, one leg per LEG_S, then at rest back at the start."""
    corners = start + np.array([[0, 0, 0], [SIDE_M, 0, 0], [SIDE_M, SIDE_M, 0], [0, SIDE_M, 0], [0, 0, 0]])
    leg = min(int(t // LEG_S), 3)
    s = float(np.clip((t - leg * LEG_S) / LEG_S, 0.0, 1.0)) if t < 4 * LEG_S else 1.0
    return corners[leg] + s * (corners[leg + 1] - corners[leg])


SQUARE_DURATION_S = 4 * LEG_S


def delta_chunk_rows(measured_tcp: np.ndarray, elapsed_s: float, start: np.ndarray) -> np.ndarray:
    """ee_delta@1 rows (HORIZON x 7) that lead from the measured TCP along the square."""
    path = [measured_tcp] + [square(elapsed_s + (i + 1) * PERIOD_S, start) for i in range(HORIZON)]
    deltas = np.diff(np.array(path), axis=0)
    return np.column_stack([deltas, np.zeros((HORIZON, 3)), np.full(HORIZON, GRIPPER_OPENING)])


class SquareFollower:
    """Plays the 4 Hz policy that follows the square, and scores the tool against it.

    Feed it every joint state's time and TCP: `rows_if_due` says when a chunk is due and what it
    holds; `record` keeps the tracking error once the first chunks took hold (after 1 s).
    """

    SETTLED_AFTER_S = 1.0

    def __init__(self, t0: float, start_tcp: np.ndarray):
        self.t0, self.start = t0, np.asarray(start_tcp, dtype=float)
        self._next_send = t0
        self.errors: list[float] = []

    def rows_if_due(self, now: float, measured_tcp: np.ndarray) -> np.ndarray | None:
        if now < self._next_send:
            return None
        self._next_send = now + REPLAN_S
        return delta_chunk_rows(measured_tcp, now - self.t0, self.start)

    def record(self, now: float, measured_tcp: np.ndarray) -> None:
        if now - self.t0 > self.SETTLED_AFTER_S:
            self.errors.append(float(np.linalg.norm(measured_tcp - square(now - self.t0, self.start))))

    def elapsed(self, now: float) -> float:
        return now - self.t0

    def rmse(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.errors))))
