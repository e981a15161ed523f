"""Which waypoints to follow from now on, given the action chunks received so far.

`ChunkAggregator` turns the chunks (each H timed joint targets) into the waypoints `trajectory.StreamingTrajectory`
follows: the newest chunk, ACT's temporal ensemble, or execute-first-k. Times are seconds on the executor's
clock; DoF order joint1..joint6 (rad), then the gripper opening (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ssm_vla.interface import DRIVER_JOINT_NAMES

from ssm_vla_policy.execution.trajectory import DOFS, TIME_EPS_S

# Waypoint times handed to Ruckig are rounded to this. They are differences of absolute stamps, whose
# round-off depends on how large the stamps are: the same chunk 10.4 s or 10.6 s into a sim run
# would otherwise be planned a few 1e-16 s apart, and contact turns that into a different episode.
TIME_QUANTUM_S = 1e-6

AGGREGATION_MODES = ("replace", "temporal_ensemble", "first_k")
# ACT (Zhao et al. 2023) weights its ensemble w_i = exp(-m * i) with m = 0.01 per policy step.
ACT_ENSEMBLE_DECAY = 0.01
# Diffusion Policy's n_action_steps: execute 8 of each chunk, then replan.
DEFAULT_FIRST_K = 8


@dataclass(frozen=True, eq=False)
class _Chunk:
    start_s: float
    period_s: float
    actions: np.ndarray  # H x DOFS, read-only
    order: int  # arrival order, breaks ties between equal start times

    @property
    def end_s(self) -> float:
        return self.start_s + (len(self.actions) - 1) * self.period_s

    @property
    def row_times(self) -> np.ndarray:
        return self.start_s + self.period_s * np.arange(len(self.actions))

    def covers(self, times: np.ndarray) -> np.ndarray:
        return (times >= self.start_s - TIME_EPS_S) & (times <= self.end_s + TIME_EPS_S)

    def at(self, times: np.ndarray) -> np.ndarray:
        """Targets at `times` (len(times) x DOFS), linear between rows: exact on the chunk's own rows."""
        rows = np.clip((times - self.start_s) / self.period_s, 0.0, len(self.actions) - 1)
        below = np.floor(rows + 1e-9).astype(int).clip(0, len(self.actions) - 1)
        above = np.minimum(below + 1, len(self.actions) - 1)
        frac = np.clip(rows - below, 0.0, 1.0)[:, None]
        return self.actions[below] * (1.0 - frac) + self.actions[above] * frac


class ChunkAggregator:
    """Which waypoints to follow from now on, given the chunks received so far.

    Modes (AGGREGATION_MODES):
    - "replace": the newest chunk's rows at or after now; a new chunk replaces the old at once.
    - "temporal_ensemble": ACT's temporal ensemble. At each of the newest chunk's row times from now
      on, the weighted mean of every chunk covering that time (older chunks interpolated linearly
      between their rows). Weight exp(-m * age), age counted in control periods from the oldest
      covering chunk's start: the oldest weighs most, as in ACT (w_0 is the oldest action), and
      with one chunk per control period the age is ACT's index i. m = `ensemble_decay`; larger m
      follows new chunks sooner.
    - "first_k": execute-first-k-then-replan. A chunk is committed for k rows' time from when it
      became active; newer chunks are ignored until then, after which the newest takes over (and is
      committed in turn). The active chunk's later rows stay in the waypoints so the arm does not
      brake at row k, and keep it moving if the next chunk is late.

    "Newest" means the latest start time (ties: the later arrival). Times are plain seconds on one
    clock; a monotonic clock keeps full float resolution (epoch seconds only hold ~0.2 us).
    """

    def __init__(
        self,
        mode: str = "replace",
        control_period_s: float = 0.02,
        ensemble_decay: float = ACT_ENSEMBLE_DECAY,
        first_k: int = DEFAULT_FIRST_K,
    ):
        """`control_period_s`: the policy's step, one chunk row (not the 5 ms servo period)."""
        if mode not in AGGREGATION_MODES:
            raise ValueError(f"unknown aggregation mode {mode!r}; expected one of {', '.join(AGGREGATION_MODES)}")
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise ValueError(f"control_period_s must be finite and positive; got {control_period_s}")
        if not (math.isfinite(ensemble_decay) and ensemble_decay >= 0.0):
            raise ValueError(f"ensemble_decay must be finite and non-negative; got {ensemble_decay}")
        if isinstance(first_k, bool) or not isinstance(first_k, (int, np.integer)) or first_k < 1:
            raise ValueError(f"first_k must be a positive integer; got {first_k!r}")
        self.mode = mode
        self.control_period_s = float(control_period_s)
        self.ensemble_decay = float(ensemble_decay)
        self.first_k = int(first_k)
        self._chunks: list[_Chunk] = []  # sorted by (start, arrival)
        self._arrivals = 0
        self._active: _Chunk | None = None  # first_k: the committed chunk
        self._commit_until_s = -math.inf

    @property
    def chunk_count(self) -> int:
        return len(self._chunks)

    def add(self, chunk_start_time_s: float, actions, period_s: float | None = None) -> None:
        """Register a chunk: row i is the target at chunk_start_time_s + i * period_s (default: control period)."""
        period = self.control_period_s if period_s is None else period_s
        if not math.isfinite(chunk_start_time_s):
            raise ValueError(f"chunk start time must be finite; got {chunk_start_time_s}")
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"chunk period must be finite and positive; got {period}")
        rows = np.array(actions, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != DOFS:
            raise ValueError(f"chunk must be H x {DOFS} joint targets ({', '.join(DRIVER_JOINT_NAMES)}); "
                             f"got shape {rows.shape}")
        if rows.shape[0] == 0:
            raise ValueError("chunk is empty: it needs at least one row")
        bad = ~np.isfinite(rows)
        if bad.any():
            row, dof = np.argwhere(bad)[0]
            raise ValueError(f"chunk is not finite: row {row}, {DRIVER_JOINT_NAMES[dof]} is {rows[row, dof]}")
        rows.flags.writeable = False
        self._arrivals += 1
        self._chunks.append(_Chunk(float(chunk_start_time_s), float(period), rows, self._arrivals))
        self._chunks.sort(key=lambda c: (c.start_s, c.order))
        if self.mode == "first_k" and self._active is None:
            self._activate(self._chunks[-1], self._chunks[-1].start_s)
        self._prune()

    def targets(self, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Waypoints from now on: (times relative to now, n; positions, n x 7). Empty when expired."""
        chunk = self._selected(now_s)
        if chunk is None:
            return np.empty(0), np.empty((0, DOFS))
        times = chunk.row_times
        keep = times >= now_s - TIME_EPS_S
        times = times[keep]
        if self.mode == "temporal_ensemble":
            positions = self._ensemble(times)
        else:
            positions = chunk.actions[keep]
        return np.round((times - now_s) / TIME_QUANTUM_S) * TIME_QUANTUM_S, np.array(positions)

    def expired(self, now_s: float) -> bool:
        """True when nothing is left to execute at now or later."""
        chunk = self._selected(now_s)
        return chunk is None or chunk.end_s < now_s - TIME_EPS_S

    def clear(self) -> None:
        """Forget every chunk (new episode, after an e-stop)."""
        self._chunks.clear()
        self._active = None
        self._commit_until_s = -math.inf

    # -- internals

    def _selected(self, now_s: float) -> _Chunk | None:
        """The chunk whose row grid the waypoints follow now."""
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite; got {now_s}")
        if not self._chunks:
            return None
        newest = self._chunks[-1]
        if self.mode != "first_k":
            return newest
        if newest is not self._active:
            consumed = now_s >= self._commit_until_s - TIME_EPS_S or self._active.end_s < now_s - TIME_EPS_S
            if consumed:
                self._activate(newest, max(newest.start_s, min(self._commit_until_s, now_s)))
        return self._active

    def _activate(self, chunk: _Chunk, since_s: float) -> None:
        self._active = chunk
        self._commit_until_s = since_s + self.first_k * chunk.period_s
        self._prune()

    def _prune(self) -> None:
        """Drop chunks that end before the newest begins: no mode can use them again."""
        newest_start = self._chunks[-1].start_s
        self._chunks = [c for c in self._chunks
                        if c is self._active or c.end_s >= newest_start - TIME_EPS_S]

    def _ensemble(self, times: np.ndarray) -> np.ndarray:
        chunks = self._chunks
        cover = np.array([c.covers(times) for c in chunks])  # chunks x times
        starts = np.array([c.start_s for c in chunks])
        oldest = np.where(cover, starts[:, None], np.inf).min(axis=0)  # per time, among covering chunks
        age = np.where(cover, (starts[:, None] - oldest[None, :]) / self.control_period_s, 0.0)
        weights = np.where(cover, np.exp(-self.ensemble_decay * age), 0.0)
        values = np.array([c.at(times) for c in chunks])  # chunks x times x DOFS
        return np.einsum("ct,ctd->td", weights, values) / weights.sum(axis=0)[:, None]
