"""3D global localization as laser2d's state machine (`prism_loc.relocalization.global_localizer`): search once,
verify the candidates over moving scans, commit only when one dominates, "ambiguous" otherwise.

    searching --(candidates)--> pending: waiting for motion --(a counted scan)--> verifying k/n
    verifying --(k >= bbs_verify_scans, best posterior >= bbs_commit_posterior, its fit >= reloc3d_min_fit)--> committed
    verifying --(k reaches bbs_verify_max_scans undecided)--> ambiguous

Each hypothesis is a full map <- base transform (K, 4, 4) carried by the backend's motion between scans and
NDT-registered again (odometry drift and a guess's error are absorbed there, as laser2d's windowed re-match does):
with odometry (ndt3d) every hypothesis moves as the odometry did and is registered on the counted scans; without
(lidar3d, `odom=None`) each moves at its own constant velocity (the twist between its last two registrations,
`prism_loc.lidar3d.motion`'s model) and is registered on every scan, the best one's motion standing in for the
odometry of the motion gate. A counted scan adds its NDT score to each hypothesis's evidence:

    l_k = sum over points of the point's score / (-d1)    (Magnusson 2009 eq. 6.10 in units of a perfect point)

posterior = softmax(L / bbs_verify_temperature) with L <- reloc3d_evidence_memory * L + l at each counted scan; the
temperature tempers the evidence of neighbouring points that see the same surface, the memory that of scans of
the same place: each place's NDT voxels hold their own survey noise, so one of two identical buildings fits the
same scan 0.3-1 % better on every scan (3-4 of 400 points' worth), and summed in full that bias alone takes one
twin to a posterior of 0.61-0.86 in 8 scans that cannot tell them apart (tests/test_global3d_twins.py), below the
commit. The default sums in full (1.0): a memory of 0.5 held the twins at 0.39-0.50, but it caps a real weak cue
the same way, and the pillar room (tests/test_studio_relocalization_progress.py) then never committed. The
motion gate (`prism_loc.relocalization.verify.moved_enough`, laser2d's) counts a scan only after
bbs_verify_min_translation or bbs_verify_min_rotation of motion since the last counted one, so standing still
between twins cannot decide them. The randomness (RANSAC of the levelling, the draw of NDT points) comes from
the generator passed in: the same scans and seed give the same numbers.
"""

from __future__ import annotations

import copy
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from prism_loc.backend import EstimatorState
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.global3d.search import Candidates3d, GlobalSearch3d, planar_of
from prism_loc.ndt import NdtVoxelMap
from prism_loc.relocalization.report import report_relocalization
from prism_loc.relocalization.verify import moved_enough

if TYPE_CHECKING:  # the ground grid is ndt3d's, which imports this package: no import at run time
    from prism_loc.ndt3d.ground import GroundGrid

MIN_SCAN_POINTS = 30  # fewer points: no search and no evidence (six unknowns)
DRAWN_SCAN_POINTS = 2000  # at most, of the last scan handed to the studio to draw at each candidate (K copies)
# Changing one of these rebuilds the projection and the search's tables; the others are read at each scan.
TABLE_FIELDS = ("bbs_depth", "bbs_likelihood_std", "bbs_require_free", "reloc3d_grid_resolution",
                "reloc3d_band_low", "reloc3d_band_high")  # fmt: skip


@dataclass
class _State:
    status: str = "searching"
    started: float | None = None
    search: Candidates3d | None = None
    search_odom: np.ndarray | None = None  # (3,) planar odometry at the last search attempt
    transforms: np.ndarray | None = None  # (K, 4, 4) hypotheses, map <- base at the last scan
    log_likelihood: np.ndarray | None = None  # (K,)
    fits: np.ndarray | None = None  # (K,) score per point at the last counted (or search) scan
    odom: np.ndarray | None = None  # (4, 4) motion frame pose at the last scan
    odom_at_count: np.ndarray | None = None  # (4, 4) at the last counted (or search) scan
    twists: np.ndarray | None = None  # (K, 6) body twists (m/s, rad/s) of the hypotheses, without odometry
    last_stamp: float | None = None  # s, of the last scan the hypotheses were moved to
    counted: int = 0
    committed_index: int | None = None
    committed_stamp: float | None = None
    scans_used: int = 0
    skipped: Counter = field(default_factory=Counter)
    scan: np.ndarray | None = None  # (<= DRAWN_SCAN_POINTS, 3) float32, the last scan in the base frame, for drawing


def planar(transform: np.ndarray) -> np.ndarray:
    """(3,) x, y, yaw of one (4, 4) transform."""
    return planar_of(transform)[0]


def drawn_scan(points_base: np.ndarray) -> np.ndarray:
    """(<= DRAWN_SCAN_POINTS, 3) float32: every n-th point of a scan, enough to see a candidate's fit by eye (a
    stride, not a draw, so drawing takes nothing from the generator the search's numbers come from)."""
    points = np.asarray(points_base).reshape(-1, 3)
    return points[:: max(1, -(-len(points) // DRAWN_SCAN_POINTS))].astype(np.float32)  # stride first: a 128-ring cloud


class GlobalLocalizer3d:
    """Finds a 3D sensor on a .pcd map with no prior; the search's tables are built at the first `start`."""

    def __init__(
        self, params: Relocalization3dParams, map_points: np.ndarray, ground: GroundGrid, ndt_map: NdtVoxelMap
    ) -> None:
        self.params, self.map_points, self.ground, self.ndt_map = params, map_points, ground, ndt_map
        self._search: GlobalSearch3d | None = None
        self._tracked_points = 0  # points of the last constant-velocity registration
        self._s = _State()

    @property
    def searcher(self) -> GlobalSearch3d:
        if self._search is None:
            self._search = GlobalSearch3d(self.params, self.map_points, self.ground, self.ndt_map)
        return self._search

    def set_params(self, params: Relocalization3dParams, ground: GroundGrid, ndt_map: NdtVoxelMap) -> None:
        """New parameters (and the backend's ground grid and NDT map, which may have been rebuilt)."""
        rebuild = any(getattr(params, n) != getattr(self.params, n) for n in TABLE_FIELDS)
        rebuild |= ground is not self.ground or ndt_map is not self.ndt_map
        self.params, self.ground, self.ndt_map = params, ground, ndt_map
        if rebuild:
            self._search = None
        elif self._search is not None:
            self._search.params = self._search.matcher.params = params

    def start(self, stamp: float) -> None:
        """Forget everything and search the whole map at the next scan."""
        self._s = _State(started=float(stamp))

    def add_scan(
        self,
        stamp: float,
        points_base: np.ndarray,
        sensor_offset: np.ndarray,
        odom: np.ndarray | None,
        rng: np.random.Generator,
    ) -> str:
        """Feed one scan: points (M, 3) in the base frame (deskewed to the stamp), the sensor's origin (3,) in the
        base frame, and the base's pose (4, 4) in the odometry frame at the stamp (None: no odometry, the
        hypotheses move at constant velocity); returns the status."""
        s = self._s
        s.scan = drawn_scan(points_base)  # the hypotheses are moved to this scan's stamp below, whatever happens
        if s.status in ("committed", "ambiguous") or len(points_base) < MIN_SCAN_POINTS or s.transforms is None:
            self._follow_odometry(odom)
        if s.status in ("committed", "ambiguous"):
            s.skipped["decided"] += 1
            return s.status
        if len(points_base) < MIN_SCAN_POINTS:
            s.skipped[f"fewer than {MIN_SCAN_POINTS} points"] += 1
            return s.status
        if s.transforms is None:
            self._first_search(float(stamp), points_base, sensor_offset, odom, rng)
            return s.status
        if odom is None:
            self._track(float(stamp), points_base, rng)  # moved and registered: the best one's motion is the odometry
        else:
            self._follow_odometry(odom)
        if not moved_enough(self.params, planar(s.odom_at_count), planar(s.odom)):
            s.skipped["waiting for motion"] += 1
            return s.status
        if odom is not None:
            s.transforms, s.fits, n = self._refine(points_base, s.transforms, rng)
        else:
            n = self._tracked_points
        # the sum of eq. 6.10 over the points / -d1, the older scans' discounted (see reloc3d_evidence_memory)
        s.log_likelihood = self.params.reloc3d_evidence_memory * s.log_likelihood + s.fits * n
        s.odom_at_count = s.odom.copy()
        s.counted += 1
        s.scans_used += 1
        self._decide(float(stamp))
        return s.status

    def _follow_odometry(self, odom: np.ndarray | None) -> None:
        """Each hypothesis moved as the base was since the last scan (nothing without odometry or hypotheses)."""
        s = self._s
        if odom is None or s.transforms is None:
            return
        odom = np.asarray(odom, dtype=float).reshape(4, 4)
        s.transforms = s.transforms @ (np.linalg.inv(s.odom) @ odom)
        s.odom = odom

    def _refine(self, points, transforms, rng) -> tuple[np.ndarray, np.ndarray, int]:
        ndt_points = self.searcher.ndt_points(points, rng)
        refined, fits = self.searcher.refine(ndt_points, transforms)
        return refined, fits, len(ndt_points)

    def _track(self, stamp: float, points, rng) -> None:
        """Without odometry: every hypothesis predicted at its constant velocity, registered, its velocity renewed."""
        # lidar3d's constant-velocity model, imported here: the lidar3d package imports ndt3d, which imports this one
        from prism_loc.lidar3d.motion import body_twist, se3_matrix

        s = self._s
        dt = stamp - s.last_stamp
        if not dt > 0.0:
            return
        predicted = np.stack([t @ se3_matrix(w * dt) for t, w in zip(s.transforms, s.twists, strict=True)])
        best = int(np.argmax(s.log_likelihood))
        refined, s.fits, self._tracked_points = self._refine(points, predicted, rng)
        s.twists = np.stack([body_twist(a, b, dt) for a, b in zip(s.transforms, refined, strict=True)])
        s.odom = s.odom @ np.linalg.inv(s.transforms[best]) @ refined[best]
        s.transforms, s.last_stamp = refined, stamp

    def _first_search(self, stamp: float, points, sensor_offset, odom, rng) -> None:
        s = self._s
        odom = np.eye(4) if odom is None else np.asarray(odom, dtype=float).reshape(4, 4)
        if s.search_odom is not None and not moved_enough(self.params, s.search_odom, planar(odom)):
            s.skipped["waiting for motion"] += 1  # a failed search is retried once the view has changed
            return
        s.search = self.searcher.search(points, sensor_offset, rng)
        s.search_odom = planar(odom)
        s.scans_used += 1
        if len(s.search.transforms):
            s.transforms = s.search.transforms.copy()
            s.fits = s.search.fits.copy()
            s.log_likelihood = s.fits * s.search.points_scored  # the sum of eq. 6.10 over the points / -d1
            s.odom, s.odom_at_count = odom.copy(), odom.copy()
            s.twists, s.last_stamp = np.zeros((len(s.transforms), 6)), stamp
            s.status = "pending: waiting for motion"

    def _decide(self, stamp: float) -> None:
        s, p = self._s, self.params
        posteriors = self.posteriors
        best = int(np.argmax(posteriors))
        if (
            s.counted >= p.bbs_verify_scans
            and posteriors[best] >= p.bbs_commit_posterior
            and (s.fits[best] >= p.reloc3d_min_fit)
        ):
            s.status, s.committed_index, s.committed_stamp = "committed", best, stamp
        elif s.counted >= p.bbs_verify_max_scans:
            s.status = "ambiguous"
        else:
            goal = p.bbs_verify_scans if s.counted < p.bbs_verify_scans else p.bbs_verify_max_scans
            s.status = f"verifying {s.counted}/{goal}"

    # --- what the backend, the studio and the evaluation read ---
    @property
    def status(self) -> str:
        return self._s.status

    @property
    def transforms(self) -> np.ndarray:
        """(K, 4, 4) hypotheses at the last scan (map <- base)."""
        return np.zeros((0, 4, 4)) if self._s.transforms is None else self._s.transforms.copy()

    @property
    def posteriors(self) -> np.ndarray:
        s = self._s
        if s.log_likelihood is None:
            return np.zeros(0)
        z = s.log_likelihood / self.params.bbs_verify_temperature
        w = np.exp(z - z.max())
        return w / w.sum()

    @property
    def committed_transform(self) -> np.ndarray | None:
        s = self._s
        return None if s.committed_index is None else s.transforms[s.committed_index].copy()

    @property
    def committed_velocity(self) -> np.ndarray | None:
        """(3,) m/s in the map frame: the committed hypothesis's constant velocity, estimated only without odometry
        (`_track`: the twist between its last two registrations); None before a commit."""
        s = self._s
        if s.committed_index is None:
            return None
        k = s.committed_index
        return s.transforms[k, :3, :3] @ s.twists[k, :3]

    @property
    def committed_stamp(self) -> float | None:
        return self._s.committed_stamp

    @property
    def last_search(self) -> Candidates3d | None:
        return self._s.search

    def fill_state(self, state: EstimatorState) -> None:
        s = self._s
        report_relocalization(
            state,
            status=s.status,
            candidates=planar_of(self.transforms),
            scores=np.zeros(0) if s.fits is None else s.fits.copy(),
            posteriors=self.posteriors,
            search_time_s=0.0 if s.search is None else s.search.search_time_s,
            scans_used=s.scans_used,
            skipped=s.skipped,
            started=s.started,
            committed_stamp=s.committed_stamp,
            committed_index=s.committed_index,
        )
        state.drawables["candidates3d"] = {
            "transforms": self.transforms,
            "posteriors": self.posteriors,
        }
        if s.scan is not None and s.transforms is not None:  # the scan once: the studio puts it at each transform
            state.drawables["candidates3d"]["scan"] = s.scan.copy()
        if self._search is not None:  # built at a search's first scan; the grid is a copy, the state is the app's
            grid, p = self._search.grid, self.params
            state.drawables["projection"] = {
                "origin": grid.origin[:2].copy(),
                "resolution": grid.resolution,
                "occupancy": grid.data.copy(),
                "band": np.array([p.reloc3d_band_low, p.reloc3d_band_high]),
            }
        if s.search is not None:
            state.diagnostics["reloc3d_tilt_rad"] = s.search.levelling.tilt
            state.diagnostics["reloc3d_projected_points"] = float(s.search.projected_points)

    def snapshot(self) -> _State:
        return copy.deepcopy(self._s)

    def restore(self, snapshot: _State) -> None:
        self._s = copy.deepcopy(snapshot)
