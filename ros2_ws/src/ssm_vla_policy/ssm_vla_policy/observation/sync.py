"""Approximate-time matching of the camera set with the joint state (ROS-free; stamps are seconds).

The rule, in order:

1. Pairs. Per camera, each colour frame is paired with the depth frame nearest in stamp, if that is
   within `slop_s`. The pair's stamp is the colour stamp (depth is registered to colour). Cameras
   without depth (OpenCV capture) pair a colour frame with nothing.
2. The frame set. A set is attempted whenever every camera has a pair newer than the one it last
   contributed. The anchor is the oldest of the cameras' newest pairs; every camera contributes its
   pair nearest the anchor. Nothing that arrives later can match the anchor better (stamps of one
   topic arrive in order), so a set that does not fit is refused at once, not waited for.
3. The reference. The reference clock is the cameras': the reference time is the midpoint of the
   set's camera stamps (for synchronised cameras, their common stamp), and it becomes the
   Observation's header.stamp. Observations are triggered by complete camera sets, so a lock-step
   sim, which waits for an answer stamped with its frame time, gets one promptly. The joint state is
   the one nearest the reference among the states received so far, if within `slop_s`; states are
   not waited for (at 200 Hz the nearest is a few ms off) unless none within the slop has arrived
   yet. sync_skew_s is max |part stamp - reference| over the cameras and the joint state, within
   `slop_s` by this rule. In the sim bridge camera stamps are joint-state ticks: skew 0, or one
   5 ms tick when the frame is taken before its tick's state has been read.
4. Refusals. A set is refused, and its frames discarded, when a pair is older than `max_age_s`
   (now - stamp), when the cameras are too far apart for any reference to be within `slop_s` of all
   of them, or when no joint state is within `slop_s` of the set and none nearer can still come (a
   set waits while the newest state is older than the set and fresh, or before the first state). A set that comes sooner than
   0.9 / rate_hz after the previous reference is skipped (the rate cap).
5. No repeats. A frame is used at most once: after every decision (used, refused or skipped) the
   decided frames and everything older are removed, and a frame not newer than its camera's last
   used one is discarded on arrival. A camera that stops therefore stops the observations; it never
   lets an old frame be sent again.

A stream whose stamp goes back by more than `max(1 s, 2 * max_age_s)` from its previous one (a
restarted sim or a looping bag) resets the buffers, since nothing before the jump can be matched
with what follows.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

RATE_TOLERANCE = 0.9  # a set counts as due once 90 % of the period passed: stamps jitter


@dataclass(frozen=True)
class CameraMatch:
    stamp: float  # the colour frame's stamp
    rgb: Any
    depth: Any  # None for a camera without depth
    depth_stamp: float | None


@dataclass(frozen=True)
class MatchedSet:
    reference: float  # the camera set's time: the Observation's header.stamp
    state_stamp: float  # the matched joint state's stamp
    state: Any
    cameras: dict[str, CameraMatch]
    skew_s: float  # max |part stamp - reference| over cameras and joint state


@dataclass
class CameraCounters:
    rgb_received: int = 0
    depth_received: int = 0
    used: int = 0
    skipped: int = 0  # left out by the rate cap
    dropped: int = 0  # colour frames never used for any other reason (no pair, out of slop, stale, overflow)


@dataclass
class _Camera:
    rgb: deque = field(default_factory=deque)  # (stamp, payload), oldest first, all unused
    depth: deque = field(default_factory=deque)
    newest_rgb: float | None = None  # newest stamp ever received, for health (the buffers get emptied)
    newest_depth: float | None = None
    last_used: float = float("-inf")
    last_matched: float | None = None  # stamp of the colour frame in the newest published set
    resent: bool = False  # that frame arrived again since
    counters: CameraCounters = field(default_factory=CameraCounters)


class ApproximateTimeSync:
    """Buffers camera frames and joint states and forms matched sets by the rule in the module doc."""

    def __init__(self, cameras: Sequence[str], slop_s: float, max_age_s: float, rate_hz: float | None = None,
                 depth: bool = True, frame_buffer: int = 10, state_buffer: int = 400,
                 state_slop_s: float | None = None):
        if not cameras:
            raise ValueError("the camera set is empty")
        if len(set(cameras)) != len(cameras):
            raise ValueError(f"camera names repeat: {list(cameras)}")
        if slop_s <= 0 or max_age_s <= 0:
            raise ValueError(f"slop_s and max_age_s must be positive, got {slop_s} and {max_age_s}")
        if rate_hz is not None and rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive (or None: uncapped), got {rate_hz}")
        if frame_buffer < 1 or state_buffer < 1:
            raise ValueError("buffers must hold at least one message")
        self.slop_s, self.max_age_s, self.rate_hz, self.depth = slop_s, max_age_s, rate_hz, depth
        # Largest |state stamp - reference|: slop_s, or (lock-step sim, where frames are stamped with a state tick)
        # almost 0, so the set waits for its own tick's state rather than taking the one before when it came first.
        self.state_slop_s = slop_s if state_slop_s is None else state_slop_s
        self._frame_buffer = frame_buffer
        self._cameras = {name: _Camera() for name in cameras}
        self._states: deque = deque(maxlen=state_buffer)
        self._newest_state: float | None = None
        self._last_reference: float | None = None
        self.last_refusal: str | None = None
        self.waiting_for_state = False  # a complete camera set waits for its joint state: match on the next one
        self.refusals = 0  # how many sets or frames were refused, with last_refusal saying why
        self.resets = 0

    # -- input -----------------------------------------------------------------------------------
    def add_state(self, stamp: float, state: Any) -> None:
        self._note_time(stamp, self._newest_state)
        if self._states and stamp <= self._states[-1][0]:
            return  # a repeated or out-of-order state adds nothing the buffer does not have
        self._states.append((stamp, state))
        self._newest_state = stamp

    def add_rgb(self, camera: str, stamp: float, payload: Any) -> None:
        cam = self._camera(camera)
        self._note_time(stamp, cam.newest_rgb)
        cam.counters.rgb_received += 1
        cam.newest_rgb = stamp if cam.newest_rgb is None else max(cam.newest_rgb, stamp)
        if stamp == cam.last_matched:
            cam.resent = True  # the driver sent the published frame again: see take_resent()
            return
        if stamp <= cam.last_used or (cam.rgb and stamp <= cam.rgb[-1][0]):
            cam.counters.dropped += 1  # would repeat (or reorder) a frame already decided on
            return
        if len(cam.rgb) == self._frame_buffer:
            cam.rgb.popleft()
            cam.counters.dropped += 1
        cam.rgb.append((stamp, payload))

    def add_depth(self, camera: str, stamp: float, payload: Any) -> None:
        cam = self._camera(camera)
        if not self.depth:
            raise ValueError(f"{camera}: depth frame for a camera set configured without depth")
        self._note_time(stamp, cam.newest_depth)
        cam.counters.depth_received += 1
        cam.newest_depth = stamp if cam.newest_depth is None else max(cam.newest_depth, stamp)
        if stamp <= cam.last_used - self.slop_s or (cam.depth and stamp <= cam.depth[-1][0]):
            return
        if len(cam.depth) == self._frame_buffer:
            cam.depth.popleft()
        cam.depth.append((stamp, payload))

    # -- matching ----------------------------------------------------------------------------------
    def match(self, now: float) -> MatchedSet | None:
        """The next matched set, or None (waiting, or refused: see last_refusal)."""
        self.waiting_for_state = False
        pairs: dict[str, list] = {}
        for name, cam in self._cameras.items():
            self._prune_unpairable(name, cam)
            found = self._pairs(cam)
            if not found:
                return None  # waiting for this camera
            pairs[name] = found
        anchor = min(found[-1][0] for found in pairs.values())
        chosen = {name: min(found, key=lambda p: abs(p[0] - anchor)) for name, found in pairs.items()}

        stale = {name: now - p[0] for name, p in chosen.items() if now - p[0] > self.max_age_s}
        if stale:
            name, age = max(stale.items(), key=lambda kv: kv[1])
            self._refuse(f"{name}: newest usable rgb/depth pair is {age:.2f} s old (max_age_s {self.max_age_s:g})")
            for name in stale:  # keep the fresh cameras' frames: they may still match
                self._discard(name, now - self.max_age_s, "dropped")
            return None

        stamps = [p[0] for p in chosen.values()]
        if max(stamps) - min(stamps) > 2 * self.slop_s:
            anchor_camera = min(chosen, key=lambda n: chosen[n][0])
            far = max(chosen, key=lambda n: chosen[n][0])
            self._refuse(f"{far}: no rgb/depth pair within slop {self.slop_s:g} s of {anchor_camera} at "
                         f"{anchor:.3f} s (nearest {chosen[far][0]:.3f} s)")
            self._discard(anchor_camera, anchor, "dropped")  # nothing later can match the anchor
            return None

        middle = (max(stamps) + min(stamps)) / 2
        state = self._nearest_state(middle)
        if state is None or abs(state[0] - middle) > self.state_slop_s:
            if self._newest_state is None or (self._newest_state < middle + self.state_slop_s and
                                              now - self._newest_state <= self.max_age_s):
                # A nearer state may still be on its way (or the first one: a subscription can match
                # after the camera's did): wait for it. problems() reports a state stream that is missing.
                self.waiting_for_state = True
                return None
            nearest = "none received" if state is None else f"nearest {state[0]:.3f} s"
            self._refuse(f"joint state: none within slop {self.state_slop_s:g} s of the camera set at {middle:.3f} s "
                         f"({nearest})")
            self._decide(chosen, "dropped")
            return None

        reference = middle
        if (self.rate_hz is not None and self._last_reference is not None
                and reference - self._last_reference < RATE_TOLERANCE / self.rate_hz):
            self._decide(chosen, "skipped")
            return None
        self._decide(chosen, "used")
        for name, pair in chosen.items():
            self._cameras[name].last_matched, self._cameras[name].resent = pair[0], False
        self._last_reference = reference
        return MatchedSet(
            reference=reference,
            state_stamp=state[0],
            state=state[1],
            cameras={name: CameraMatch(p[0], p[1], p[2], p[3]) for name, p in chosen.items()},
            skew_s=max(abs(s - reference) for s in [*stamps, state[0]]),
        )

    def take_resent(self) -> bool:
        """True once every camera re-sent the frame of the newest matched set (and nothing newer came).

        The lock-step sim bridge re-sends a tick's messages while it waits for an answer, for a node
        that missed them; the same Observation (same header.stamp) may then be published again.
        This is the same capture delivered twice, not an old frame standing in for a missing new one.
        """
        cams = self._cameras.values()
        if all(c.resent for c in cams):
            for c in cams:
                c.resent = False
            return True
        return False

    # -- health ----------------------------------------------------------------------------------
    def problems(self, now: float) -> list[str]:
        """Why no observation can be formed right now: missing or stale streams (empty: none)."""
        out = []
        streams = ("rgb", "depth") if self.depth else ("rgb",)
        for name, cam in self._cameras.items():
            for stream in streams:
                newest = cam.newest_rgb if stream == "rgb" else cam.newest_depth
                if newest is None:
                    out.append(f"{name}: no {stream} received yet")
                elif now - newest > self.max_age_s:
                    out.append(f"{name}: newest {stream} is {now - newest:.2f} s old (max_age_s {self.max_age_s:g})")
        if self._newest_state is None:
            out.append("joint state: none received yet")
        elif now - self._newest_state > self.max_age_s:
            out.append(f"joint state: newest is {now - self._newest_state:.2f} s old (max_age_s {self.max_age_s:g})")
        return out

    def counters(self, camera: str) -> CameraCounters:
        return self._camera(camera).counters

    def newest_stamp(self, camera: str) -> float | None:
        return self._camera(camera).newest_rgb

    # -- internals -----------------------------------------------------------------------------------
    def _camera(self, name: str) -> _Camera:
        try:
            return self._cameras[name]
        except KeyError:
            raise ValueError(f"unknown camera {name!r}; the synchronised set is {', '.join(self._cameras)}") from None

    def _note_time(self, stamp: float, previous: float | None) -> None:
        if previous is not None and stamp < previous - max(1.0, 2 * self.max_age_s):
            self._reset()

    def _reset(self) -> None:
        for cam in self._cameras.values():
            cam.rgb.clear()
            cam.depth.clear()
            cam.newest_rgb = cam.newest_depth = None
            cam.last_used = float("-inf")
            cam.last_matched, cam.resent = None, False
        self._states.clear()
        self._newest_state = None
        self._last_reference = None
        self.resets += 1

    def _pairs(self, cam: _Camera) -> list[tuple[float, Any, Any, float | None]]:
        """(stamp, rgb, depth, depth stamp) for every buffered colour frame that has its depth, oldest first."""
        if not self.depth:
            return [(t, rgb, None, None) for t, rgb in cam.rgb]
        if not cam.depth:
            return []
        out = []
        for t, rgb in cam.rgb:
            td, depth = min(cam.depth, key=lambda d: abs(d[0] - t))
            if abs(td - t) <= self.slop_s:
                out.append((t, rgb, depth, td))
        return out

    def _prune_unpairable(self, name: str, cam: _Camera) -> None:
        """Drop colour frames no depth can pair with any more (every depth to come is newer than the
        newest one), and depth frames too old for any colour frame to come or buffered."""
        if not self.depth or not cam.depth:
            return
        newest_depth = cam.depth[-1][0]
        while cam.rgb and cam.rgb[0][0] < newest_depth - self.slop_s and all(
                abs(d[0] - cam.rgb[0][0]) > self.slop_s for d in cam.depth):
            t = cam.rgb.popleft()[0]
            cam.counters.dropped += 1
            self._refuse(f"{name}: rgb at {t:.3f} s has no depth within slop {self.slop_s:g} s")
        # Colour frames still to come are newer than the newest one received (one topic arrives in
        # order), so with none buffered a depth frame stays useful up to slop before that one: depth
        # may run frames ahead of its colour (separate topics, taken in any order).
        if cam.rgb:
            oldest_rgb = cam.rgb[0][0]
        else:
            oldest_rgb = float("-inf") if cam.newest_rgb is None else cam.newest_rgb
        oldest_useful = oldest_rgb - self.slop_s
        while len(cam.depth) > 1 and cam.depth[0][0] < oldest_useful:
            cam.depth.popleft()

    def _nearest_state(self, t: float) -> tuple[float, Any] | None:
        best = None
        for stamp, state in reversed(self._states):  # newest first: the match is near the end
            if best is None or abs(stamp - t) < abs(best[0] - t):
                best = (stamp, state)
            if stamp < t - self.slop_s:
                break
        return best

    def _decide(self, chosen: dict[str, tuple], outcome: str) -> None:
        for name, pair in chosen.items():
            self._discard(name, pair[0], outcome, decided=True)

    def _discard(self, name: str, up_to: float, outcome: str, decided: bool = False) -> None:
        """Remove `name`'s colour frames stamped up to `up_to` (and the depth that went with them).

        With decided=True the newest removed frame is the one decided on (counted as `outcome`) and
        the older ones were passed over (dropped)."""
        cam = self._cameras[name]
        removed = 0
        while cam.rgb and cam.rgb[0][0] <= up_to:
            cam.rgb.popleft()
            removed += 1
        while cam.depth and cam.depth[0][0] <= up_to + (self.slop_s if decided else 0.0):
            if decided and cam.rgb and abs(cam.depth[0][0] - cam.rgb[0][0]) <= abs(cam.depth[0][0] - up_to):
                break  # nearer to the next colour frame: leave it for that one
            cam.depth.popleft()
        if decided and removed:
            setattr(cam.counters, outcome, getattr(cam.counters, outcome) + 1)
            cam.counters.dropped += removed - 1
            cam.last_used = max(cam.last_used, up_to)
        else:
            cam.counters.dropped += removed
            cam.last_used = max(cam.last_used, up_to)

    def _refuse(self, reason: str) -> None:
        self.last_refusal = reason
        self.refusals += 1
