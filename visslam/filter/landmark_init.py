"""When a newly seen landmark enters the state: the landmark-initialization policy, a component.

A landmark is initialized from one stereo observation with a confident Gaussian (stereo
triangulation, :mod:`visslam.filter.initialize`). When that observation is a mismatch (an
outlier of the front end) the landmark enters the state far from its point, no gate can tell
(nothing predicts a first observation), and it stays wrong: on ``kitti03_like`` a dozen such
landmarks carry map errors of up to 400 m and make the landmark NEES ~1000.

Policies, chosen by name (``[filter] landmark_init``, ``--landmark-init``):

- ``immediate``: the first usable observation initializes the landmark (the course's rule);
- ``two-view``: the first observation initializes the landmark as now, on probation: it enters
  the map only when its first update passes the gate, i.e. when the second observation agrees
  with the first under the joint covariance (the landmark's triangulation and its correlation
  with the pose: the chi-square test of the prediction from the first view at the current pose
  covariance). A landmark whose first update is rejected never updated anything (a rejected
  observation changes nothing, and augmentation only appends), so it is dropped from the state
  exactly, is not mapped, and its column starts again from the rejected observation (which may
  have been the good one). A landmark whose track ends before any accepted update is not
  mapped either. No observation is lost when the views agree;
- ``delayed``: the first observation is held, not used; the landmark enters the state only
  when a later observation of it agrees with the held one. The test is a chi-square test (the
  filter's gate probability, 4 dof) of the new observation against its prediction from the held
  triangulation carried by the motion since the hold: the relative pose ``Gamma`` is the product
  of the body twists between the two frames (what dead reckoning integrates), its right
  perturbation error ``xi`` has the covariance ``Q <- F Q F' + W`` (the process noise of those
  steps only: ``T_k = T_j Gamma exp(xi^)`` holds for the true poses whatever the filter's own
  pose error, so the test does not depend on the absolute pose covariance), and

      S = H_m (G_z V G_z') H_m' + H_xi Q H_xi' + V,   NIS = r' S^-1 r,  r = z_k - h(Gamma, m_j)

  with ``m_j`` the held point in the IMU frame of its frame. A passing landmark is initialized
  from the new observation at the current pose (the usual augmentation); a failing one holds the
  new observation instead (the mismatch may have been either), so a track with one bad first
  observation enters one frame later. A hold older than ``max_gap`` frames is dropped.

Approximations: the test linearizes the triangulation (far, low-disparity points are skewed,
as for the Cartesian chart's initialization: it may refuse a good far pair, which then enters a
frame later) and, with level-frame velocities, ignores the twist's tilt Jacobian.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera, observation_jacobians, triangulate_world
from visslam.errors import ConfigError
from visslam.filter.gate import Gate, mahalanobis
from visslam.filter.initialize import triangulation_covariance

LANDMARK_INITS = ("immediate", "two-view", "delayed")
DEFAULT_LANDMARK_INIT = "two-view"
MAX_GAP = 5  # frames a held observation waits for a second one


def check(name: object) -> None:
    """Raise :class:`ConfigError` unless ``name`` is a landmark-initialization policy."""
    if not isinstance(name, str) or name not in LANDMARK_INITS:
        raise ConfigError(f"landmark_init must be one of {', '.join(LANDMARK_INITS)}, got {name!r}")


class LandmarkInit:
    """Decides which newly seen landmarks enter the state this frame.

    Parameters
    ----------
    name : "immediate", "two-view" or "delayed"
    camera : StereoCamera, gate : the Gate of the agreement test (on a 4-dof NIS)
    pixel_variance : (4,) diagonal of V, min_disparity_px : as the filter's
    n_ids : size of the landmark id space (see :meth:`grow`)
    """

    def __init__(self, name: str, camera: StereoCamera, gate: Gate, pixel_variance: NDArray[np.float64],
                 min_disparity_px: float, n_ids: int, max_gap: int = MAX_GAP) -> None:
        check(name)
        self.name, self.camera, self.gate = name, camera, gate
        self.V = np.asarray(pixel_variance, dtype=np.float64)
        self.min_disparity_px, self.max_gap = float(min_disparity_px), int(max_gap)
        self._held_frame = np.full(n_ids, -1, np.int64)  # frame of the held observation per id (-1: none)
        self._held_m = np.zeros((n_ids, 3))  # held point in the IMU frame of its frame
        self._held_cov = np.zeros((n_ids, 3, 3))  # its covariance G_z V G_z'
        self._motion: dict[int, tuple[NDArray, NDArray]] = {}  # hold frame j -> (imu_j_T_imu_now, Q)
        self.n_held = 0  # observations held (first views)
        self.n_refused = 0  # second views that disagreed with the first
        self.n_unconfirmed = 0  # two-view: landmarks ended before an accepted update (not mapped)

    @property
    def on_probation(self) -> bool:
        """True when a landmark without an accepted update is dropped at its first rejection and
        never mapped (``two-view``)."""
        return self.name == "two-view"

    def grow(self, n_ids: int) -> None:
        """Extend the id space to ``n_ids`` (new ids hold nothing)."""
        extra = n_ids - self._held_frame.shape[0]
        if extra > 0:
            self._held_frame = np.concatenate([self._held_frame, np.full(extra, -1, np.int64)])
            self._held_m = np.concatenate([self._held_m, np.zeros((extra, 3))])
            self._held_cov = np.concatenate([self._held_cov, np.zeros((extra, 3, 3))])

    def after_predict(self, u: NDArray[np.float64], tau: float, W: NDArray[np.float64]) -> None:
        """Carry the relative motions of the holds by one step of body twist ``u`` (6,) over
        ``tau`` s with body noise covariance W (6, 6): ``Gamma <- Gamma exp(tau u^)``,
        ``Q <- F Q F' + W``, ``F = exp(-tau ad(u))``."""
        if self.name != "delayed" or not self._motion:
            return
        step, F = se3.exp(tau * np.asarray(u, np.float64)), se3.transition(u, tau)
        for j, (G, Q) in self._motion.items():
            self._motion[j] = (G @ step, F @ Q @ F.T + W)

    def admit(self, k: int, ids: NDArray[np.int64], z: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(L,) True for the landmarks ``ids`` (L,) to initialize from their observations z (L, 4)
        at frame k; the others are held (their observation is not used)."""
        if self.name != "delayed":
            return np.ones(ids.shape[0], bool)
        j = self._held_frame[ids]
        held = (j >= 0) & (j < k) & (k - j <= self.max_gap)
        admit = np.zeros(ids.shape[0], bool)
        for frame in np.unique(j[held]):
            rows = np.flatnonzero(held & (j == frame))
            admit[rows] = self.agree(int(frame), ids[rows], z[rows])
        self.n_refused += int(np.count_nonzero(held & ~admit))
        self._held_frame[ids[admit]] = -1
        hold = np.flatnonzero(~admit)
        if hold.size:
            m, _, G_z, valid = triangulate_world(self.camera, np.eye(4), z[hold], self.min_disparity_px)
            valid &= np.all(np.isfinite(m), axis=1)
            admit[hold[~valid]] = True  # let the usual initialization refuse (and count) them
            hold, m, G_z = hold[valid], m[valid], G_z[valid]
            self._held_frame[ids[hold]] = k
            self._held_m[ids[hold]] = m
            self._held_cov[ids[hold]] = triangulation_covariance(G_z, self.V)
            self.n_held += int(hold.size)
            if hold.size:
                self._motion[k] = (np.eye(4), np.zeros((6, 6)))
        live = set(np.unique(self._held_frame[self._held_frame >= k - self.max_gap]).tolist())
        self._motion = {f: v for f, v in self._motion.items() if f in live}
        return admit

    def agree(self, j: int, ids: NDArray[np.int64], z: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(L,) the chi-square agreement test of z (L, 4) at the current frame with the holds of
        ``ids`` made at frame j (see the module docstring)."""
        Gamma, Q = self._motion[j]
        z_hat, H_xi, H_m = observation_jacobians(self.camera, Gamma, self._held_m[ids])
        # S = H_m Sigma_m H_m' + H_xi Q H_xi' + V
        S = H_m @ self._held_cov[ids] @ np.swapaxes(H_m, 1, 2) + H_xi @ Q @ np.swapaxes(H_xi, 1, 2) + np.diag(self.V)
        return self.gate.accept(mahalanobis(z - z_hat, S))

    def describe(self) -> str:
        """One line for the results' info."""
        if self.name == "immediate":
            return "immediate (a landmark enters the state at its first usable observation)"
        if self.name == "two-view":
            return (f"two-view (a landmark is mapped once its first update passes the gate): {self.n_refused} "
                    f"dropped at a rejected first update, {self.n_unconfirmed} ended unconfirmed")
        return (f"delayed (a first observation is held until a second agrees, chi-square at the gate): "
                f"{self.n_held} held, {self.n_refused} second views disagreed")
