"""People over time: stable integer track ids, births, survival through short occlusions,
re-identification, deaths, and each track's One-Euro smoothing.

Every set, :class:`PersonTracker` takes the set's people (3D skeletons, each with the track whose
crops found it, if any) and gives each an id:

1. A person found through a track's own crops (``hint``) continues that track when its pelvis is
   within the gate of the track's prediction; otherwise the crops read somebody else, the hint is
   refused (counted in ``refused_hints``: the would-be id switch) and the person is matched as in 2.
2. The other people are matched to the tracks not continued in this set (those seen last set and
   those lost for less than ``lost_timeout_s``) by an optimal gated assignment
   (:func:`lt_core.assignment.gated_assignment`) on the distance between the person's pelvis and
   the track's pelvis predicted at constant velocity; the gate grows with the time since the
   track was last seen (``reid_radius_m`` + ``max_speed_m_s`` x elapsed): re-identification.
3. A person matched to no track starts a *tentative* track with a new id (ids are never reused);
   it is *confirmed* (born) once seen in ``birth_frames`` consecutive sets. A tentative track that
   misses a set is dropped without ever having been born.
4. A confirmed track not seen for ``lost_timeout_s`` ends (``ended``); :meth:`reset` ends all.

Positions are in the tracker's ``unit`` (the pipeline's model unit); the settings are in metres
and converted once. Time is the set's stamp in seconds; callers reset the tracker when time goes
back (the node's set processor does, on a bag loop).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..assignment import gated_assignment
from ..filters import OneEuroFilter
from ..skeleton import PELVIS
from ..units import unit_scale

__all__ = ["PersonTracker", "Track", "TrackerConfig", "TrackUpdate", "pelvis_of"]


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`PersonTracker` (``PipelineConfig``'s ``track_*`` fields)."""

    birth_frames: int = 3  # consecutive sets before a track is confirmed (1: at once)
    lost_timeout_s: float = 1.0  # a confirmed track survives this long unseen (occlusions)
    reid_radius_m: float = 0.5  # gate of a track's prediction, plus ...
    max_speed_m_s: float = 2.5  # ... this speed times the time since it was last seen

    def validate(self) -> None:
        if (
            isinstance(self.birth_frames, bool)
            or not isinstance(self.birth_frames, int)
            or self.birth_frames < 1
        ):
            raise ValueError(f"track_birth_frames must be an integer >= 1, got {self.birth_frames!r}")
        for name in ("lost_timeout_s", "reid_radius_m", "max_speed_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"track {name} must be a finite number > 0, got {value!r}")


def pelvis_of(points: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """(3,) the pelvis of a (J, 3) skeleton, or the mean of its valid joints without one; None
    when no joint is valid."""
    if valid[PELVIS]:
        return points[PELVIS]
    if not valid.any():
        return None
    return points[valid].mean(axis=0)


@dataclass
class Track:
    """One person's track. ``skeleton`` (J, 3) is the last seen one, NaN where it was invalid."""

    track_id: int
    skeleton: np.ndarray
    pelvis: np.ndarray
    last_time: float
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hits: int = 1  # consecutive sets it was seen in
    confirmed: bool = False
    filter: OneEuroFilter | None = None

    def elapsed(self, t: float) -> float:
        return max(t - self.last_time, 0.0)

    def predicted(self, t: float) -> np.ndarray:
        """(J, 3) the skeleton moved at the track's velocity to time ``t``."""
        return self.skeleton + self.velocity * self.elapsed(t)


@dataclass(frozen=True)
class TrackUpdate:
    """What :meth:`PersonTracker.update` did with one set's people.

    track_ids: per person, its track id (0 for a person with no valid joint: not tracked).
    confirmed: per person, whether its track is confirmed.
    keypoints_3d: per person (J, 3), smoothed by its track's filter when smoothing is on.
    born: ids confirmed in this set; ended: ids that ended in this set.
    refused_hints: people found through a track's crops that were too far from it.
    """

    track_ids: tuple[int, ...]
    confirmed: tuple[bool, ...]
    keypoints_3d: tuple[np.ndarray, ...]
    born: tuple[int, ...] = ()
    ended: tuple[int, ...] = ()
    refused_hints: int = 0


class PersonTracker:
    """Tracks of people (see the module docstring). Not thread-safe: one caller, the pipeline."""

    def __init__(self, config: TrackerConfig | None = None, unit: str = "mm"):
        self.config = config or TrackerConfig()
        self.config.validate()
        per_m = unit_scale("m", unit)
        self._reid_radius = self.config.reid_radius_m * per_m
        self._max_speed = self.config.max_speed_m_s * per_m
        self.unit = unit
        self._tracks: dict[int, Track] = {}
        self._next_id = 1
        self._last_time: float | None = None
        self._filter_settings: tuple[float, float] | None = None  # (min_cutoff Hz, beta 1/unit)

    # -- state ------------------------------------------------------------------------------------
    @property
    def tracks(self) -> list[Track]:
        """The live tracks (confirmed or tentative), by id."""
        return [self._tracks[k] for k in sorted(self._tracks)]

    def seen_last_set(self) -> list[Track]:
        """Tracks updated by the previous call (those whose crops are worth reading now)."""
        return [tr for tr in self.tracks if tr.last_time == self._last_time]

    def reserve_ids_through(self, last_id: int) -> None:
        """New tracks get ids above ``last_id`` (a tracker taking over from another one, e.g. in a
        model process started again, never reuses the old one's ids)."""
        self._next_id = max(self._next_id, int(last_id) + 1)

    def predicted(self, track_id: int, t: float) -> np.ndarray | None:
        """(J, 3) track ``track_id``'s skeleton moved to time ``t``; None if it has no track."""
        track = self._tracks.get(track_id)
        return None if track is None else track.predicted(t)

    def reset(self) -> tuple[int, ...]:
        """Forget every track (time went back, cameras changed); returns the confirmed ids ended."""
        ended = tuple(k for k, tr in sorted(self._tracks.items()) if tr.confirmed)
        self._tracks.clear()
        self._last_time = None
        return ended

    def set_filter(self, min_cutoff_hz: float | None, beta_per_m: float = 0.0) -> None:
        """One-Euro smoothing of every track's joints (``min_cutoff_hz`` None: off). ``beta`` in
        1/m as the node's parameter; converted to the tracker's unit here. Filters restart."""
        if min_cutoff_hz is None:
            self._filter_settings = None
        else:
            OneEuroFilter(min_cutoff_hz, beta_per_m)  # validates
            self._filter_settings = (float(min_cutoff_hz), beta_per_m * unit_scale(self.unit, "m"))
        for tr in self._tracks.values():
            tr.filter = None

    # -- the per-set update ----------------------------------------------------------------------
    def update(
        self,
        t: float,
        people: Sequence[tuple[np.ndarray, np.ndarray, int | None]],
    ) -> TrackUpdate:
        """Ids for one set's people.

        Args:
            t: the set's time, seconds (not before the previous call's; else call :meth:`reset`).
            people: per person ``(keypoints_3d (J, 3), valid (J,), hint)``, ``hint`` the id of
                the track whose crops found the person, or None.
        """
        cfg = self.config
        n = len(people)
        ids = [0] * n
        pelvises = [pelvis_of(np.asarray(p), np.asarray(v, dtype=bool)) for p, v, _ in people]
        open_tracks = dict(self._tracks)  # not yet continued in this set
        refused = 0

        def gate(track: Track) -> float:
            return self._reid_radius + self._max_speed * track.elapsed(t)

        # 1. Continuations through a track's own crops.
        for k, (_, _, hint) in enumerate(people):
            if hint is None or pelvises[k] is None:
                continue
            track = open_tracks.get(hint)
            predicted = None if track is None else track.pelvis + track.velocity * track.elapsed(t)
            if predicted is not None and np.linalg.norm(pelvises[k] - predicted) < gate(track):
                ids[k] = hint
                del open_tracks[hint]
            else:
                refused += 1
        # 2. Re-identification of the others among the tracks not continued.
        rest = [k for k in range(n) if ids[k] == 0 and pelvises[k] is not None]
        candidates = list(open_tracks.values())
        if rest and candidates:
            predicted = np.stack([tr.pelvis + tr.velocity * tr.elapsed(t) for tr in candidates])
            cost = np.linalg.norm(np.stack([pelvises[k] for k in rest])[:, None] - predicted[None], axis=-1)
            gates = np.array([gate(tr) for tr in candidates])
            # Relative to each track's gate, so that leaving a person unmatched (a new track) costs
            # the same as a match at the gate: nobody is re-identified as another's track just so
            # that everyone is matched.
            cost = np.where(cost < gates[None], cost / gates[None], np.inf)
            for r, c in zip(*gated_assignment(cost, 1.0, unmatched_cost=1.0)):
                ids[rest[r]] = candidates[c].track_id
                del open_tracks[candidates[c].track_id]
        # 3. New tentative tracks.
        for k in range(n):
            if ids[k] == 0 and pelvises[k] is not None:
                ids[k] = self._next_id
                self._next_id += 1

        born, keypoints, confirmed = [], [], []
        for k, (points, valid, _) in enumerate(people):
            points, valid = np.asarray(points, dtype=np.float64), np.asarray(valid, dtype=bool)
            if ids[k] == 0:
                keypoints.append(points)
                confirmed.append(False)
                continue
            track = self._tracks.get(ids[k])
            if track is None:
                track = Track(ids[k], np.where(valid[:, None], points, np.nan), pelvises[k], t)
                self._tracks[ids[k]] = track
            else:
                self._continue(track, t, points, valid, pelvises[k])
            if not track.confirmed and track.hits >= cfg.birth_frames:
                track.confirmed = True
                born.append(track.track_id)
            keypoints.append(self._smooth(track, t, points, valid))
            confirmed.append(track.confirmed)

        # 4. Tracks not seen in this set.
        ended = []
        for track_id, track in list(open_tracks.items()):
            if not track.confirmed:
                del self._tracks[track_id]  # a tentative track must be seen in consecutive sets
            elif t - track.last_time > cfg.lost_timeout_s:
                del self._tracks[track_id]
                ended.append(track_id)
            else:
                track.hits = 0
        self._last_time = t
        return TrackUpdate(
            track_ids=tuple(ids),
            confirmed=tuple(confirmed),
            keypoints_3d=tuple(keypoints),
            born=tuple(born),
            ended=tuple(sorted(ended)),
            refused_hints=refused,
        )

    def _continue(self, track: Track, t: float, points, valid, pelvis) -> None:
        dt = track.elapsed(t)
        if dt > 0:
            measured = (pelvis - track.pelvis) / dt
            speed = np.linalg.norm(measured)
            if speed > self._max_speed:  # a jump of the estimate, not a motion
                measured *= self._max_speed / speed
            # Seen in the previous set: blend; after a gap the old velocity says little.
            track.velocity = 0.5 * track.velocity + 0.5 * measured if track.hits else measured
        track.skeleton = np.where(valid[:, None], points, track.predicted(t))
        track.pelvis = pelvis
        track.last_time = t
        track.hits += 1

    def _smooth(self, track: Track, t: float, points, valid) -> np.ndarray:
        if self._filter_settings is None:
            return points
        if track.filter is None:
            min_cutoff, beta = self._filter_settings
            track.filter = OneEuroFilter(min_cutoff, beta, max_gap=self.config.lost_timeout_s)
        return track.filter(t, points, valid)
