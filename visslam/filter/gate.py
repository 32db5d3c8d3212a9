"""Outlier gates and robust weights: components of the update, chosen apart from the estimator.

An update sees each observation's NIS ``r' S^-1 r`` (its Mahalanobis distance under the
predicted innovation covariance). A :class:`Gate` decides from it which observations are used;
:class:`RobustWeights` then scale the noise of the used ones (``R_i / w_i``; an M-estimator's
iteratively reweighted step, or a heavy-tailed noise model). The defaults: the chi-square gate
of the course and identity weights (every accepted observation at its nominal noise).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri  # chi-square quantile without importing scipy.stats (~1 s)

from visslam.errors import ConfigError


def mahalanobis(r: NDArray[np.float64], S_blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    """(L,) ``r' S^-1 r`` of innovations r (L, d) with covariances S_blocks (L, d, d); inf where
    not computable (a singular block, non-finite or negative values)."""
    nis = np.full(r.shape[0], np.inf)
    if r.shape[0]:
        try:
            sol = np.linalg.solve(S_blocks, r[..., None])[..., 0]
            nis = np.einsum("li,li->l", r, sol)
        except np.linalg.LinAlgError:  # a singular block: each block on its own
            for i in range(r.shape[0]):
                try:
                    nis[i] = r[i] @ np.linalg.solve(S_blocks[i], r[i])
                except np.linalg.LinAlgError:
                    pass
    return np.where(np.isfinite(nis) & (nis >= 0), nis, np.inf)


class Gate(ABC):
    """Which observations an update uses, from their NIS."""

    @abstractmethod
    def accept(self, nis: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(L,) bool from the NIS (L,) (inf where it could not be computed)."""


@dataclass(frozen=True)
class ChiSquareGate(Gate):
    """Accept an observation whose NIS is finite and at most ``threshold`` (a chi-square
    quantile; inf accepts every finite NIS)."""

    threshold: float

    @classmethod
    def from_probability(cls, probability: float, dof: int = 4) -> ChiSquareGate:
        """The gate at the chi-square (``dof``) quantile ``probability`` (inf at 1)."""
        # chi2.ppf(g, dof) = chdtri(dof, 1 - g), the upper-tail inverse
        return cls(float(chdtri(dof, 1.0 - probability)) if probability < 1.0 else float("inf"))

    def accept(self, nis: NDArray[np.float64]) -> NDArray[np.bool_]:
        return np.isfinite(nis) & (nis <= self.threshold)


class RobustWeights(ABC):
    """Weights of the accepted observations: observation i's noise is used as ``R_i / w_i``."""

    @abstractmethod
    def weights(self, nis: NDArray[np.float64], dof: int) -> NDArray[np.float64] | None:
        """(L,) weights in (0, 1] from the NIS (L,) of observations of ``dof`` rows, or None
        for all ones (the update then uses the noise as predicted, with no extra work)."""


class IdentityWeights(RobustWeights):
    """Every accepted observation at its nominal noise (the Gaussian model)."""

    def weights(self, nis: NDArray[np.float64], dof: int) -> None:
        return None


IDENTITY_WEIGHTS = IdentityWeights()


@dataclass(frozen=True)
class HuberWeights(RobustWeights):
    """Huber's M-estimator on the whitened innovation's length ``e = sqrt(NIS)``: ``w = 1`` for
    ``e <= k``, else ``k / e`` (the IRLS weight of the Huber loss; the noise grows linearly with
    the residual beyond ``k`` standard deviations)."""

    k: float = 3.0

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, (int, float)) or not 0.0 < self.k < 1e6:
            raise ConfigError(f"huber_k must be a number in (0, 1e6), got {self.k!r}")

    def weights(self, nis: NDArray[np.float64], dof: int) -> NDArray[np.float64]:
        e = np.sqrt(np.maximum(nis, 0.0))
        return np.where(e <= self.k, 1.0, self.k / np.maximum(e, self.k))


@dataclass(frozen=True)
class StudentTWeights(RobustWeights):
    """A Student-t noise model with ``nu`` degrees of freedom: the EM weight of a d-variate t,
    ``w = (nu + d) / (nu + NIS)``, capped at 1 (the nominal noise is the inliers' covariance, the
    weight only inflates it). ``nu -> inf`` is the Gaussian (identity weights)."""

    nu: float = 5.0

    def __post_init__(self) -> None:
        if isinstance(self.nu, bool) or not isinstance(self.nu, (int, float)) or not 0.0 < self.nu <= 1e12:
            raise ConfigError(f"student_nu must be a number in (0, 1e12], got {self.nu!r}")

    def weights(self, nis: NDArray[np.float64], dof: int) -> NDArray[np.float64]:
        return np.minimum(1.0, (self.nu + dof) / (self.nu + np.maximum(nis, 0.0)))


ROBUST_WEIGHTS = ("none", "huber", "student-t")


def robust_weights(name: str, huber_k: float = 3.0, student_nu: float = 5.0) -> RobustWeights:
    """The RobustWeights component named ``name`` ("none", "huber" or "student-t") with its parameter."""
    if name == "none":
        return IDENTITY_WEIGHTS
    if name == "huber":
        return HuberWeights(huber_k)
    if name == "student-t":
        return StudentTWeights(student_nu)
    raise ConfigError(f"robust must be one of {', '.join(ROBUST_WEIGHTS)}, got {name!r}")
