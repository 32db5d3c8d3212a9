"""Options of a filter run (everything except the data), loadable from TOML and CLI flags."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from visslam.core.stereo import ObservationJacobians
from visslam.errors import ConfigError
from visslam.filter import landmark_init, observation_noise, track_policy
from visslam.filter.gate import ChiSquareGate, RobustWeights, robust_weights
from visslam.filter.landmark_init import DEFAULT_LANDMARK_INIT
from visslam.filter.noise import NoiseConfig, noise_overrides_from_toml, read_toml
from visslam.filter.track_policy import DEFAULT_SPLIT_AFTER, DEFAULT_TRACK_POLICY

PoseSource = Literal["deadreckoning", "truth"]
ExtrinsicFix = Literal["none", "flip", "invert-translation", "flip+invert-translation", "auto"]
EXTRINSIC_FIXES: tuple[str, ...] = ("auto", "none", "flip", "invert-translation", "flip+invert-translation")
CODE_ONLY = frozenset({"noise", "observation_jacobians"})  # fields no options table sets (noise: its own table)


@dataclass(frozen=True)
class FilterConfig:
    """Filter options.

    Attributes
    ----------
    noise : NoiseConfig, the W and V the filter assumes
    gate_probability : probability of the per-landmark chi-square gate (4 dof) on the NIS;
        an observation whose NIS exceeds its quantile is rejected as an outlier
    min_disparity_px : observations with disparity ``uL - uR`` at or below this are skipped
        (neither triangulated nor used as updates: their depth is unobservable)
    min_depth_m : an update is skipped when the landmark's predicted depth is below this
        (point behind or at the camera, where the projection Jacobian is meaningless)
    fix_extrinsic : "none", "flip" (``imu_T_cam = diag(1,-1,-1,1) imu_T_cam``), "invert-translation"
        (the stored extrinsic's ``t <- -R t``), "flip+invert-translation" or "auto" (apply the
        doctor's two extrinsic verdicts); applied by :func:`visslam.filter.run.run_filter`
    poses : pose source in mapping mode: dead reckoning or the file's ground truth
    initial_pose_sigma : std of the initial pose error (m and rad) in predict and SLAM; the
        first pose defines the world frame, so the default is a tiny value that only keeps
        the covariance positive definite
    variant : SLAM filter variant, "ekf", "fej" or "inekf" (:mod:`visslam.filter.variants`);
        predict and mapping are the same for every variant
    landmark_chart : SLAM landmark coordinates, "inverse_depth" (anchored; the default) or
        "cartesian" (:mod:`visslam.filter.charts`); every variant takes either
    covariance_update : form of the joint update's covariance, "symmetric" (Cholesky,
        ``P - (L^-1 C')'(L^-1 C')``) or "joseph"; equal in exact arithmetic
    track_policy : what consecutive gate rejections of a landmark mean, "split" (its column
        changed feature: end it, start a new one) or "keep" (:mod:`visslam.filter.track_policy`)
    split_after : consecutive rejections that split a column (``split`` only), >= 1
    velocity_frame : frame of the file's linear velocities, "body" (the course's convention),
        "level" (heading-only, KITTI's OXTS ``vf, vl, vu``) or "auto" (the velocity-frame doctor
        decides, "body" when it cannot tell); see :mod:`visslam.filter.velocity_frame`, resolved
        by :func:`visslam.filter.run.run_filter`
    msckf_window : clones the ``msckf`` filter keeps (its sliding window), an integer in [2, 100]
    msckf_min_track : observations a feature track needs to be used by ``msckf``, in [2, 100]
    landmark_init : when a new landmark enters the state, "immediate" (its first usable
        observation), "two-view" (initialized from it, mapped only once its first update passes
        the gate) or "delayed" (the first observation held until a second one agrees with it);
        :mod:`visslam.filter.landmark_init`
    robust : robust weights of the accepted observations (:mod:`visslam.filter.gate`), "none"
        (the Gaussian model), "huber" (``huber_k``, in standard deviations of the whitened
        innovation, > 0) or "student-t" (``student_nu`` degrees of freedom, > 0)
    observation_noise : each observation's pixel noise, "constant" (the noise's sigma_pixel) or
        "age" (``V + a diag(age_step_px^2)`` at track age ``a`` frames, a random-walk drift of
        the tracker; :mod:`visslam.filter.observation_noise`)
    age_step_px : (4,) drift step per frame of ``uL, vL, uR, vR`` (px) for "age", >= 0
    observation_jacobians : None (:func:`visslam.core.stereo.observation_jacobians`) or another
        stereo measurement function with Jacobians, ``(camera, world_T_imu, m_world) -> (z_hat,
        H_pose, H_m)``, used by the Cartesian chart's filters and by mapping: a model passed in
        from code (e.g. a deliberately broken one, to show the consistency harness catches it);
        not an option of files or the command line. Picklable (a module-level function or
        class) when runs go to worker processes.
    """

    noise: NoiseConfig = field(default_factory=NoiseConfig)
    gate_probability: float = 0.999
    min_disparity_px: float = 1.0
    min_depth_m: float = 0.1
    fix_extrinsic: ExtrinsicFix = "none"
    poses: PoseSource = "deadreckoning"
    initial_pose_sigma: float = 1e-6
    variant: str = "inekf"
    covariance_update: str = "symmetric"
    landmark_chart: str = "inverse_depth"
    track_policy: str = DEFAULT_TRACK_POLICY
    split_after: int = DEFAULT_SPLIT_AFTER
    velocity_frame: str = "body"
    msckf_window: int = 20
    msckf_min_track: int = 3
    landmark_init: str = DEFAULT_LANDMARK_INIT
    robust: str = "none"
    huber_k: float = 3.0
    student_nu: float = 5.0
    observation_noise: str = "constant"
    age_step_px: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    observation_jacobians: ObservationJacobians | None = None

    def __post_init__(self) -> None:
        for name in ("gate_probability", "min_disparity_px", "min_depth_m", "initial_pose_sigma"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):  # e.g. a quoted TOML value
                raise ConfigError(f"{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.noise, NoiseConfig):
            raise ConfigError(f"noise must be a NoiseConfig, got {type(self.noise).__name__}")
        if not 0.0 < self.gate_probability <= 1.0:
            raise ConfigError(f"gate_probability must be in (0, 1], got {self.gate_probability}")
        if not self.min_disparity_px >= 0.0:
            raise ConfigError(f"min_disparity_px must be >= 0, got {self.min_disparity_px}")
        if not self.min_depth_m > 0.0:
            raise ConfigError(f"min_depth_m must be > 0, got {self.min_depth_m}")
        if self.fix_extrinsic not in EXTRINSIC_FIXES:
            raise ConfigError(f"fix_extrinsic must be one of {', '.join(EXTRINSIC_FIXES)}, got {self.fix_extrinsic!r}")
        if self.poses not in ("deadreckoning", "truth"):
            raise ConfigError(f"poses must be deadreckoning or truth, got {self.poses!r}")
        from visslam.filter.variants import check_name

        check_name(self.variant)
        from visslam.filter.charts import CHARTS

        if not isinstance(self.landmark_chart, str) or self.landmark_chart not in CHARTS:
            raise ConfigError(f"landmark_chart must be one of {', '.join(CHARTS)}, got {self.landmark_chart!r}")
        from visslam.filter.update import COVARIANCE_FORMS

        if not isinstance(self.covariance_update, str) or self.covariance_update not in COVARIANCE_FORMS:
            raise ConfigError(f"covariance_update must be one of {', '.join(COVARIANCE_FORMS)}, "
                              f"got {self.covariance_update!r}")
        track_policy.check(self.track_policy, self.split_after)
        landmark_init.check(self.landmark_init)
        for name in ("huber_k", "student_nu"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        robust_weights(self.robust, self.huber_k, self.student_nu)  # validates the name and its parameter
        object.__setattr__(self, "age_step_px", observation_noise.check(self.observation_noise, self.age_step_px))
        from visslam.filter.velocity_frame import CHOICES

        if not isinstance(self.velocity_frame, str) or self.velocity_frame not in CHOICES:
            raise ConfigError(f"velocity_frame must be one of {', '.join(CHOICES)}, got {self.velocity_frame!r}")
        for name in ("msckf_window", "msckf_min_track"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 2 <= value <= 100:
                raise ConfigError(f"{name} must be an integer in [2, 100], got {value!r}")
        if self.msckf_min_track > self.msckf_window + 1:  # a track spans at most the window and the new clone
            raise ConfigError(f"msckf_min_track must be at most msckf_window + 1 = {self.msckf_window + 1}, "
                              f"got {self.msckf_min_track}")
        if self.observation_jacobians is not None and not callable(self.observation_jacobians):
            raise ConfigError(f"observation_jacobians must be callable, got {self.observation_jacobians!r}")
        if not 0.0 <= self.initial_pose_sigma <= 1e3:  # m and rad; beyond, its square overflows nothing useful
            raise ConfigError(f"initial_pose_sigma must be in [0, 1000], got {self.initial_pose_sigma}")

    @property
    def gate(self) -> ChiSquareGate:
        """The per-landmark gate: chi-square (4 dof, the stereo observation's rows) at ``gate_probability``."""
        return ChiSquareGate.from_probability(self.gate_probability, dof=4)

    @property
    def robust_weights(self) -> RobustWeights:
        """The RobustWeights component named by ``robust`` with its parameter."""
        return robust_weights(self.robust, self.huber_k, self.student_nu)

    @property
    def gate_threshold(self) -> float:
        """NIS threshold: the chi-square (4 dof) quantile at ``gate_probability`` (inf at 1)."""
        return self.gate.threshold

    def with_options(self, options: Mapping[str, Any], source: str) -> FilterConfig:
        """A copy with top-level options replaced, naming ``source`` on unknown fields."""
        if not options:
            return self
        known = {f.name for f in fields(self)} - CODE_ONLY
        unknown = set(options) - known
        if unknown:
            import difflib

            hints = [m[0] for u in sorted(unknown) if (m := difflib.get_close_matches(u, known, n=1, cutoff=0.6))]
            hint = f" (did you mean {', '.join(repr(h) for h in hints)}?)" if hints else ""
            raise ConfigError(f"{source}: unknown filter option(s) {sorted(unknown)}{hint}; expected {sorted(known)}")
        try:
            return replace(self, **options)
        except ConfigError as exc:  # name where the bad value came from
            raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | Path, base: FilterConfig) -> FilterConfig:
    """Apply a TOML config file to ``base``: a ``[noise]`` table and a ``[filter]`` table.

    Example::

        [noise]
        sigma_linear_velocity = 0.2        # or [0.2, 0.1, 0.1]
        sigma_angular_velocity = 0.01
        sigma_pixel = 1.0                  # or 4 values for uL, vL, uR, vR
        [filter]
        gate_probability = 0.999
        min_disparity_px = 1.0
        variant = "inekf"                  # ekf, fej, inekf or msckf
        msckf_window = 20                  # msckf only: clones in the sliding window
        velocity_frame = "auto"            # body, level or auto
    """
    doc = read_toml(path)
    unknown = set(doc) - {"noise", "filter"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {sorted(unknown)}; expected [noise] and [filter]")
    noise = base.noise.with_overrides(noise_overrides_from_toml(doc, path), source="toml", origin=f"{path}: [noise]")
    options = doc.get("filter", {})
    if not isinstance(options, Mapping):
        raise ConfigError(f"{path}: [filter] must be a table")
    return replace(base, noise=noise).with_options(dict(options), source=str(path))
