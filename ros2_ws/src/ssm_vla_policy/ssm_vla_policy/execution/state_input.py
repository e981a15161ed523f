"""A driver joint state's times, as the executor uses them, refused when its stamp cannot be the driver's.

With cycle_trigger joint_state the stamp *is* the control cycle's time and feeds the state watchdog, which
never moves back: one state stamped in 2038 (a corrupt message, a driver bug) disabled the watchdog until
then. A stamp is refused when it is malformed (nanosec >= 1e9, negative) or further ahead of this node's
clock than clocks on one machine (or a lock-step sim's /clock and its states) ever disagree.
"""

from __future__ import annotations

from ssm_vla.interface import JointStateError

MAX_AHEAD_S = 1.0


def state_times(sec: int, nanosec: int, clock_s: float, stamp_is_now: bool,
                last_stamp_s: float | None = None) -> tuple[float, float | None]:
    """(the cycle's time, the driver's stamp or None when unstamped) of a joint state stamped (sec, nanosec).

    clock_s: this node's clock (0: not started, e.g. sim time before the first /clock: no comparison).
    stamp_is_now: cycle_trigger joint_state (a stamped state's stamp is the cycle's time). last_stamp_s: the
    previous state's stamp; a stamp within MAX_AHEAD_S of it is believed whatever this node's clock says, since
    in lock-step that clock (/clock, another subscription) can be behind by however long this process was held
    up, and a refusal that depends on that would make lock-step runs differ. Raises JointStateError naming
    the stamp."""
    if nanosec >= 1_000_000_000 or sec < 0 or nanosec < 0:
        raise JointStateError(f"joint state header.stamp {sec} s {nanosec} ns is not a time (nanosec must be "
                              "below 1e9, sec not negative)")
    stamped = bool(sec or nanosec)
    stamp = sec + nanosec * 1e-9
    # The later of the two: the driver's own last stamp keeps a lagging /clock from refusing good states, and the
    # clock lets states through again after the driver's stamps jump (a stall, a reset).
    reference = max(clock_s, last_stamp_s or 0.0)
    if stamped and clock_s > 0 and stamp > reference + MAX_AHEAD_S:
        raise JointStateError(f"joint state header.stamp {stamp:.3f} s is {stamp - clock_s:.3f} s ahead of this "
                              f"node's clock ({clock_s:.3f} s; at most {MAX_AHEAD_S:g} s is believed)")
    now = stamp if stamp_is_now and sec else clock_s
    return now, stamp if stamped else None
