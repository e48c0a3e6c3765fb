"""Temporal confirmation with ego-motion: an obstacle stands on the floor and moves in the image as
the robot's own motion says; the robot's shadow, its legs' shadows and lens artefacts do not.

When the robot moves, the floor point under a real obstacle's base moves in the image as the
camera's pinhole says (toward the bottom of the frame as the robot walks up to it, sideways as
it turns). The robot's own shadow and dirt on the lens move with the camera: they keep their
place in the image. The shadow of a swinging leg moves too, but not as the floor does.
`ArtefactFilter.step(blobs, stamp, pose)` keeps a short track of each blob the single-frame
checks accepted (matched by its last image point or by where its last floor point is now),
with the odometry pose of its frame, and decides:

- confirmed: once the floor point seen at the track's first sighting has moved `min_shift_px`
  in the image (the odometry since then through the camera model), the blob is where that
  point is now (within `gate_px`, plus 10 % of the shift for the odometry's error), not where it
  was first seen;
- an artefact: by then it is still within `gate_px` of where it was first seen, and not where
  the floor point is: it is never reported;
- reported: a confirmed blob; a blob of a track that has not seen the robot move in the last
  `still_s` (standing still, or without odometry: nothing can be told, the single-frame checks
  stand alone); and a
  blob farther than `confirm_within_m` (far away the robot's motion moves the floor by a
  fraction of a pixel a frame; neither its shadow nor its legs reach there). A near blob of a
  robot that has moved waits for its confirmation, a few centimetres of walking or a few
  degrees of turning; a real obstacle near the robot has usually been confirmed farther away.
  A blob that moves otherwise than the floor (a swinging leg's shadow) is never confirmed, and
  when the robot stops it stays held for `still_s`: a pause does not let an artefact through.
- appeared: a blob first seen nearer than `appear_within_m` where, one `appear_lookback_s`
  before (the frame's pose then, through the camera model), its floor point was in view, at
  least `min_shift_px` from where it is now (the robot walked toward it), and no blob had been
  seen there. A box standing on the floor was in view then and is seen from afar; what appears
  out of nothing that near is the robot's own doing: the shadow of a leg, or of a foot in its
  stance (which, planted, moves as the floor does and would be confirmed). It is never
  reported while its track lives. A blob coming in from the image's side as the robot turns
  was out of view then and is judged as above.

A blob cut by the image's left or right side (a box coming into view as the robot turns, or
passed close by) has the cut for one end of its base, not the box: its tracked point is the other
end, the corner of the box's base that is in view, which moves as the floor does. When a track's
blob goes from cut to whole or back, its point is another one: its reference (the first
sighting) starts again there, and an "artefact" verdict on the old point is dropped. And when the first sighting's
floor point has moved `2 min_shift_px` and the blob has neither followed it nor kept its place (the
reference was not a floor point of the obstacle: partly hidden, or merged with another blob for a
while), the reference starts again at the latest sighting: a real obstacle is then confirmed a
few centimetres of walking later, and a patch fixed in the image is still one.

Which point of a blob: the middle of its base at the base edge's row (the end of the base away
from the cut, for a blob cut by one of the image's sides: it may be confirmed there, never called
fixed, since that end may still be the cut); for a blob cut by the
image's last row (its base is out of view: the robot's own shadow is one), the middle of its far
side (its top row), taken as a floor point too: what matters is where a floor point there would
go (not judged, and reported, when that row is within CUT_TOP_MARGIN_PX of the horizon: a box as
tall as the camera is high has its top there at any distance).

No odometry (none received, or older than `odometry_max_age_s` at the frame's stamp): no
filtering. Pure logic: no bus, no clock; frames and poses come with their stamps. Poses are
(x, y, yaw) of the body B in the odometry's frame (only differences between two are used);
the camera's ground point G is `mount_x_m` ahead of B's origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared.camera import CameraModel
from shared.config import FieldError

CUT_TOP_MARGIN_PX = 20.0
ARTEFACT = "fixed in the image while the robot moved"
UNCONFIRMED = "near, and not yet where the robot's motion says (waiting for confirmation)"
APPEARED = "appeared near, where the floor was in view and clear a moment before"
SEEN_GATE_M = 0.10                     # a new blob this near a floor point seen lately is no newcomer
STILL_M, STILL_RAD = 0.002, 0.004      # the robot moved less than this since the last frame: standing still


@dataclass(frozen=True)
class TemporalConfig:
    """The `[temporal]` table of the vision config."""

    enabled: bool = True
    min_shift_px: float = 8.0          # the robot's motion moved a floor point there this much: now it can be told
    gate_px: float = 3.0               # a blob this close to a prediction is where it says
    confirm_within_m: float = 1.0      # blobs nearer than this (of a robot that moved) wait for confirmation
    still_s: float = 2.0               # ... a robot that has not moved for this long: nothing can be told
    max_gap_s: float = 1.0             # a track not seen for this long is forgotten
    odometry_max_age_s: float = 0.5    # odometry older than this at a frame's stamp is not used
    appear_within_m: float = 0.5       # a blob first seen nearer than this ... (0 = off)
    appear_lookback_s: float = 1.0     # ... where the floor was in view and clear this long before: appeared

    def __post_init__(self):
        for name in ("min_shift_px", "gate_px", "max_gap_s", "odometry_max_age_s", "still_s"):
            if not getattr(self, name) > 0.0:
                raise FieldError(f"temporal.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.appear_within_m < 0.0 or self.appear_lookback_s < 0.0:
            raise FieldError("temporal.appear_within_m", "appear_within_m and appear_lookback_s must be >= 0")
        if self.appear_lookback_s > self.max_gap_s:
            raise FieldError("temporal.appear_lookback_s", "must be at most max_gap_s (a track seen then is still known)")
        if self.confirm_within_m < 0.0:
            raise FieldError("temporal.confirm_within_m", f"must be >= 0, got {self.confirm_within_m}")
        if self.min_shift_px <= 2.0 * self.gate_px:
            raise FieldError("temporal.min_shift_px", "must be more than twice gate_px (else the two cannot be told)")


@dataclass(frozen=True)
class Pose2:
    """The body's pose (x, y m; yaw rad) in the odometry's frame at `stamp`."""

    stamp: float
    x: float
    y: float
    yaw: float


@dataclass
class Track:
    u0: float                  # image point at the first sighting
    v0: float
    p0_W: np.ndarray           # the floor point seen there, in the odometry's frame
    u: float                   # latest image point
    v: float
    p_W: np.ndarray            # the floor point seen at the latest sighting
    pose: Pose2                # ... and its pose
    last: float                # stamp of the latest sighting
    confirmed: bool = False    # it moved as the floor does
    artefact: bool = False     # it kept its place in the image
    saw_motion: bool = False   # the robot moved while it was tracked
    appeared: bool = False     # first seen near, where the floor had been in view and clear
    cut_side: int = 0          # the blob's cut by the image's sides when the reference was taken (_cut_side)


@dataclass
class ArtefactFilter:
    """See the module docstring. `step(blobs, stamp, pose)` -> (reported, [(not reported, why)])."""

    model: CameraModel
    mount_x_m: float
    cfg: TemporalConfig = field(default_factory=TemporalConfig)
    tracks: list[Track] = field(default_factory=list)
    _last_pose: Pose2 | None = None
    _last_moved: float | None = None
    _frames: list[Pose2] = field(default_factory=list)        # the poses of the frames of the last appear_lookback_s
    _seen: list[tuple[float, np.ndarray]] = field(default_factory=list)   # (stamp, floor point) of recent blobs

    def point_of(self, blob) -> tuple[float, float] | None:
        """The image point tracked for a blob (module docstring); None when it is not judged."""
        side = self._cut_side(blob)
        u = {-1: float(blob.base_u[1]), 1: float(blob.base_u[0])}.get(side, 0.5 * (blob.base_u[0] + blob.base_u[1]))
        if blob.base_cut:
            v = float(blob.bbox[1]) - 0.5
            return (u, v) if v >= self.model.v_horizon + CUT_TOP_MARGIN_PX else None
        return u, float(blob.v_edge)

    def _floor_W(self, u: float, v: float, pose: Pose2) -> np.ndarray | None:
        X, Y = self.model.ground_point(u, v)
        X, Y = float(X), float(Y)
        if not (math.isfinite(X) and math.isfinite(Y)):
            return None
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        bx, by = X + self.mount_x_m, Y                        # in B
        return np.array([pose.x + c * bx - s * by, pose.y + s * bx + c * by])

    def _project(self, p_W: np.ndarray, pose: Pose2) -> tuple[float, float] | None:
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        dx, dy = float(p_W[0]) - pose.x, float(p_W[1]) - pose.y
        bx, by = c * dx + s * dy, -s * dx + c * dy
        u, v, z = self.model.project(np.array([bx - self.mount_x_m, by, 0.0]))
        if not float(z) > 1e-6:
            return None
        return float(u), float(v)

    def _moving(self, pose: Pose2) -> bool:
        last = self._last_pose
        if last is None:
            return False
        return (math.hypot(pose.x - last.x, pose.y - last.y) > STILL_M
                or abs(math.remainder(pose.yaw - last.yaw, 2 * math.pi)) > STILL_RAD)

    def step(self, blobs: list, stamp: float, pose: Pose2 | None) -> tuple[list, list[tuple[object, str]]]:
        """Judge one frame's accepted blobs: (the ones to report, [(a blob not reported, why)])."""
        cfg = self.cfg
        self.tracks = [t for t in self.tracks if stamp - t.last <= cfg.max_gap_s and t.last <= stamp]
        if not cfg.enabled or pose is None:
            self._last_pose = pose
            return list(blobs), []
        moving = self._moving(pose)
        self._last_pose = pose
        if moving:
            self._last_moved = stamp
        recently = self._last_moved is not None and 0.0 <= stamp - self._last_moved <= cfg.still_s
        horizon = stamp - cfg.appear_lookback_s
        self._frames = [p for p in self._frames if horizon <= p.stamp < stamp]
        self._seen = [(t, p) for t, p in self._seen if horizon <= t <= stamp]
        before = self._frames[0] if self._frames else None            # the oldest frame within the lookback
        kept, held = [], []
        used: set[int] = set()
        for b in blobs:
            point = self.point_of(b)
            p_W = None if point is None else self._floor_W(point[0], point[1], pose)
            if p_W is None:
                kept.append(b)
                continue
            u, v = point
            track = self._match(u, v, pose, used)
            if track is None:
                track = Track(u, v, p_W, u, v, p_W, pose, stamp, cut_side=self._cut_side(b))
                track.appeared = recently and self._appeared(b, u, v, p_W, before)
                self.tracks.append(track)
            else:
                side = self._cut_side(b)
                if side != track.cut_side:                          # another point of the blob: start again
                    track.u0, track.v0, track.p0_W, track.cut_side = u, v, p_W, side
                    track.artefact = False                          # judged on the other point
                else:
                    self._judge(track, u, v, p_W, pose)
                track.u, track.v, track.p_W, track.pose, track.last = u, v, p_W, pose, stamp
            track.saw_motion |= recently
            used.add(id(track))
            if not track.appeared:
                self._seen.append((stamp, p_W))
            if track.appeared:
                held.append((b, APPEARED))
            elif track.artefact:
                held.append((b, ARTEFACT))
            elif track.saw_motion and not track.confirmed and b.distance_m < cfg.confirm_within_m:
                held.append((b, UNCONFIRMED))
            else:
                kept.append(b)
        self._frames.append(pose)
        return kept, held

    def _appeared(self, blob, u: float, v: float, p_W: np.ndarray, before: Pose2 | None) -> bool:
        """A new track's blob appeared near, where the floor was in view and clear `before` (the
        module docstring)."""
        cfg = self.cfg
        if cfg.appear_within_m <= 0.0 or before is None or not blob.distance_m < cfg.appear_within_m:
            return False
        if any(float(np.hypot(*(p - p_W))) < SEEN_GATE_M for _t, p in self._seen):
            return False                                    # a blob was seen there lately (a flickering box)
        then = self._project(p_W, before)
        if then is None:
            return False
        m = self.model
        in_view = 0.0 <= then[0] <= m.width - 1 and m.v_horizon + CUT_TOP_MARGIN_PX <= then[1] <= m.height - 2
        return in_view and math.hypot(then[0] - u, then[1] - v) >= cfg.min_shift_px

    def _cut_side(self, blob) -> int:
        """-1: the blob is cut by the image's left side, +1 by its right side, 0 by neither, 2 both."""
        x, _y, w, _h = blob.bbox
        left, right = x <= 0, x + w >= self.model.width
        return 2 if left and right else -1 if left else 1 if right else 0

    def _judge(self, t: Track, u: float, v: float, p_W: np.ndarray, pose: Pose2) -> None:
        """Once the floor point of the first sighting has moved `min_shift_px` in the image: the
        blob followed it (confirmed) or kept its place (an artefact); past `2 min_shift_px` with
        neither, the reference starts again here (the module docstring)."""
        cfg = self.cfg
        first = self._project(t.p0_W, pose)                 # the first sighting's floor point, now
        shift = math.inf if first is None else math.hypot(first[0] - t.u0, first[1] - t.v0)
        if shift < cfg.min_shift_px:
            return
        d_fixed = math.hypot(u - t.u0, v - t.v0)
        d_world = math.inf if first is None else math.hypot(u - first[0], v - first[1])
        if d_world <= cfg.gate_px + 0.1 * shift and d_fixed > cfg.gate_px:
            t.confirmed = True
        elif d_fixed <= cfg.gate_px and d_world > 2.0 * cfg.gate_px and not t.confirmed and t.cut_side in (0, 2):
            t.artefact = True                      # (the end of a blob cut by one side may be its cut)
        elif not (t.confirmed or t.artefact) and shift >= 2.0 * cfg.min_shift_px:
            t.u0, t.v0, t.p0_W = u, v, p_W

    def _match(self, u: float, v: float, pose: Pose2, used: set[int]) -> Track | None:
        """The track this image point continues: the nearest, within 3 gates, of its last image
        point or of where its last floor point is now."""
        best, best_d = None, 3.0 * self.cfg.gate_px
        for t in self.tracks:
            if id(t) in used:
                continue
            pred = self._project(t.p_W, pose)          # where its last floor point is now
            d = math.hypot(u - t.u, v - t.v)
            if pred is not None:
                d = min(d, math.hypot(u - pred[0], v - pred[1]))
            if d <= best_d:
                best, best_d = t, d
        return best
