"""The maths of an MSCKF feature: triangulation over its clones, Jacobians, null-space projection.

A feature seen by n clones (right-invariant pose errors ``T_c = exp(xi_c^) T_hat_c``) has the
stereo observations ``z_i = M pi(cam_T_imu T_c(i)^-1 m) + n_i``. To first order,
``T^-1 m = T_hat^-1 exp(-xi^) m = T_hat^-1 (m - rho + m^ phi)``, so with ``H_m = dz/dm``:

    r = z - h(m_hat) = H_x x + H_f e_m + n,   H_x = H_m [-I, m_hat^] (clone columns),  H_f = H_m

A global translation ``(rho, e_m) = (t, t)`` and rotation ``(phi, e_m) = (phi, -m_hat^ phi)``
are in the null space of ``[H_x, H_f]`` at *any* estimate: the invariant error keeps the 6
unobservable directions without first estimates. The feature's error is removed by the left
null space of H_f (Mourikis and Roumeliotis 2007): with ``H_f = [Q1 Q2] [T; 0]`` (QR),
``Q2' r = Q2' H_x x + Q2' n``, and ``Q2' n`` is white when the rows were whitened first
(:func:`project_out`).

Every function is batched over F features of the same track length n.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from visslam.core import se3, so3
from visslam.core.stereo import StereoCamera, triangulate
from visslam.filter.measurement import fuse_rows


def project(camera: StereoCamera, world_T_imu: NDArray, m_world: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Stereo observations of points from poses, and ``dz/dm``, batched.

    Parameters
    ----------
    world_T_imu : (..., n, 4, 4) clone poses, m_world : (..., 3) one point per row of poses

    Returns
    -------
    z : (..., n, 4), H_m : (..., n, 4, 3) ``M dpi(q) cam_R_imu R'``, depth : (..., n) in the left camera
    """
    cam_T_imu, M = _rig(camera)
    R = world_T_imu[..., :3, :3]
    p_imu = np.einsum("...ji,...j->...i", R, m_world[..., None, :] - world_T_imu[..., :3, 3])  # R'(m - p)
    q = p_imu @ cam_T_imu[:3, :3].T + cam_T_imu[:3, 3]  # left-camera point (..., n, 3)
    inv_z = 1.0 / q[..., 2]
    x, y = q[..., 0] * inv_z, q[..., 1] * inv_z
    fsu, fsv, cu, cv, fb = M[0, 0], M[1, 1], M[0, 2], M[1, 2], -M[2, 3]
    uL, v = fsu * x + cu, fsv * y + cv
    z = np.stack([uL, v, uL - fb * inv_z, v], axis=-1)  # z = M pi([q; 1])
    # dz/dq (..., 4, 3): rows uL, vL, uR, vR of M dpi(q)
    Jq = np.zeros(q.shape[:-1] + (4, 3))
    Jq[..., 0, 0] = Jq[..., 2, 0] = fsu * inv_z
    Jq[..., 1, 1] = Jq[..., 3, 1] = fsv * inv_z
    Jq[..., 0, 2] = -fsu * x * inv_z
    Jq[..., 1, 2] = Jq[..., 3, 2] = -fsv * y * inv_z
    Jq[..., 2, 2] = (-fsu * x + fb * inv_z) * inv_z
    H_m = Jq @ (cam_T_imu[:3, :3] @ np.swapaxes(R, -1, -2))  # dz/dm = dz/dq cam_R_imu R'
    return z, H_m, q[..., 2]


def _rig(camera: StereoCamera) -> tuple[NDArray, NDArray]:
    """``cam_T_imu`` and ``M`` of the camera, computed once per camera (both are properties that
    build new arrays)."""
    key = id(camera)
    if _RIG.get(key, (None,))[0] is not camera:
        _RIG.clear()
        _RIG[key] = (camera, camera.cam_T_imu, camera.M)
    return _RIG[key][1:]


_RIG: dict[int, tuple] = {}


def triangulate_track(camera: StereoCamera, world_T_imu: NDArray, z: NDArray, mask: NDArray, sigma_px: NDArray,
                      min_disparity_px: float, iterations: int = 3, tol: float = 1e-10) -> tuple[NDArray, NDArray, NDArray]:
    """Gauss-Newton triangulation of F features over their clone poses (stereo model).

    The point is parametrized by inverse depth in an anchor camera, the clone of the
    observation with the largest disparity: ``p_a = [alpha, beta, 1] / rho`` (Mourikis and
    Roumeliotis 2007), where the stereo model is nearly linear even for distant points; started
    from the anchor's stereo triangulation, it minimizes ``sum_i |(z_i - h_i) / sigma|^2`` until
    no step exceeds ``tol`` or ``iterations``. In clone i (``c_T_a = [R | t]``):
    ``q_i / rho = h_i = R [alpha, beta, 1] + rho t``, ``uL = fsu h0/h2 + cu``,
    ``uR = fsu (h0 - b rho)/h2 + cu``, ``v = fsv h1/h2 + cv``.

    Parameters
    ----------
    world_T_imu : (F, N, 4, 4) clone poses, z : (F, N, 4) observations, mask : (F, N) bool, the
        real observations (the others are padding, any finite values: they get weight 0)
    sigma_px : (4,) pixel standard deviations

    Returns
    -------
    m_world : (F, 3), cost : (F,) the whitened squared residual at the optimum (chi-square with
    4n - 3 dof if the poses were exact; inf where invalid), valid : (F,) the anchor had a
    disparity above ``min_disparity_px`` and the optimum is finite and in front of the anchor
    """
    F, N = z.shape[:2]
    rows = np.arange(F)
    _, M = _rig(camera)
    fsu, fsv, cu, cv, fb = M[0, 0], M[1, 1], M[0, 2], M[1, 2], -M[2, 3]
    best = np.argmax(np.where(mask, z[..., 0] - z[..., 2], -np.inf), axis=1)
    tri = triangulate(camera, z[rows, best], min_disparity_px)
    world_T_cam = world_T_imu @ camera.imu_T_cam  # (F, N, 4, 4)
    world_T_a = world_T_cam[rows, best]  # the anchor cameras (F, 4, 4)
    c_T_a = se3.inverse(world_T_cam) @ world_T_a[:, None]  # (F, N, 4, 4)
    R, t = c_T_a[..., :3, :3], c_T_a[..., :3, 3]
    p = np.where(tri.valid[:, None], tri.m_cam, [0.0, 0.0, 1.0])
    x = np.stack([p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], 1.0 / p[:, 2]], axis=1)  # [alpha, beta, rho]
    w = mask[..., None] / np.asarray(sigma_px, dtype=np.float64)  # (F, N, 4); 0 on padding
    fb_row = np.array([0.0, 0.0, fb, 0.0])
    dh_dx = np.stack([R[..., 0], R[..., 1], t], axis=-1)  # dh/dx = [R0, R1, t] (F, N, 3, 3): constant
    Jh = np.zeros(z.shape[:-1] + (4, 3))  # dz/dh (F, N, 4, 3); its zero entries stay zero

    def residual(x: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        h = R[..., 0] * x[:, None, 0:1] + R[..., 1] * x[:, None, 1:2] + R[..., 2] + t * x[:, None, 2:3]
        inv = 1.0 / h[..., 2]
        hx, hy = h[..., 0] * inv, h[..., 1] * inv
        uL, v = fsu * hx + cu, fsv * hy + cv
        z_hat = np.stack([uL, v, uL - fb * x[:, None, 2] * inv, v], axis=-1)
        return (z - z_hat) * w, h, inv

    r, h, inv = residual(x)
    for _ in range(iterations):
        Jh[..., 0, 0] = Jh[..., 2, 0] = fsu * inv
        Jh[..., 1, 1] = Jh[..., 3, 1] = fsv * inv
        Jh[..., 0, 2] = -fsu * h[..., 0] * inv**2
        Jh[..., 1, 2] = Jh[..., 3, 2] = -fsv * h[..., 1] * inv**2
        Jh[..., 2, 2] = -(fsu * h[..., 0] - fb * x[:, None, 2]) * inv**2
        J = Jh @ dh_dx
        J[..., 2] -= fb_row * inv[..., None]  # uR's own dependence on rho
        J = (J * w[..., None]).reshape(F, 4 * N, 3)
        g = (r.reshape(F, 1, 4 * N) @ J)[:, 0, :, None]
        JtJ = np.swapaxes(J, 1, 2) @ J  # Gauss-Newton: (J'J) dx = J' r
        try:
            step = np.linalg.solve(JtJ, g)[..., 0]
        except np.linalg.LinAlgError:
            step = (np.linalg.pinv(JtJ) @ g)[..., 0]
        x = x + step
        r, h, inv = residual(x)
        if not np.any(np.abs(step) > tol):  # NaN steps stop too: those features are invalid
            break
    cost = np.sum(r**2, axis=(1, 2))
    p_a = np.c_[x[:, :2], np.ones(F)] / x[:, 2:3]  # the anchor-camera point [alpha, beta, 1] / rho
    m = np.einsum("fij,fj->fi", world_T_a[:, :3, :3], p_a) + world_T_a[:, :3, 3]
    valid = tri.valid & (x[:, 2] > 0) & np.all(np.isfinite(m), axis=1) & np.isfinite(cost)
    return m, np.where(valid, cost, np.inf), valid


def feature_jacobians(camera: StereoCamera, world_T_imu: NDArray, m_world: NDArray, z: NDArray, mask: NDArray,
                      pixel_variance: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Whitened, row-fused residuals and Jacobians of F features of up to N observations each.

    Rows ``vL`` and ``vR`` are fused (:func:`visslam.filter.measurement.fuse_rows`, exact), then
    every row divided by its standard deviation, so the noise of the rows is ``I``; the rows of
    padding (``mask`` False) are exactly zero.

    Returns
    -------
    r : (F, 3N), H_x : (F, 3N, 6) against each row's own clone (rows 3i..3i+2: clone i),
    H_f : (F, 3N, 3), depth : (F, N)
    """
    F, N = z.shape[:2]
    z_hat, H_m, depth = project(camera, world_T_imu, m_world)
    z3, var3, _ = fuse_rows(z.reshape(-1, 4), pixel_variance)
    w = mask[..., None] / np.sqrt(var3)  # (F, N, 3)
    r = ((z3.reshape(F, N, 3) - z_hat[..., :3]) * w).reshape(F, 3 * N)
    H_f = H_m[..., :3, :] * w[..., None]  # (F, N, 3, 3); rows vL and vR of H are equal
    D = np.zeros((F, 1, 3, 6))  # [-I, m^]: d(T^-1 m) per unit of the right-invariant clone error
    D[..., :3] = -np.eye(3)
    D[:, 0, :, 3:] = so3.hat(m_world)
    H_x = H_f @ D
    return r, H_x.reshape(F, 3 * N, 6), H_f.reshape(F, 3 * N, 3), depth


def clone_jacobian(H_x: NDArray, pos: NDArray, n_clones: int) -> NDArray:
    """(F, 3N, 6C) the rows' Jacobians against the whole clone block: ``H_x`` (F, 3N, 6), each
    observation's rows against its own clone, placed at its clone ``pos`` (F, N)."""
    F, N = pos.shape
    H = np.zeros((F, N, 3, n_clones, 6))
    H[np.arange(F)[:, None], np.arange(N), :, pos, :] = H_x.reshape(F, N, 3, 6)
    return H.reshape(F, 3 * N, 6 * n_clones)


def project_out(H_f: NDArray, H_x: NDArray, r: NDArray, Q1: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Remove the feature error: the rows projected onto the left null space of ``H_f``.

    With ``H_f = [Q1 Q2] [T; 0]`` (QR; F, m, 3) the null-space rows are ``Q2' H_x`` and ``Q2' r``
    (Mourikis and Roumeliotis 2007). This returns ``Pi H_x`` and ``Pi r`` (m rows) with the
    projector ``Pi = Q2 Q2' = I - Q1 Q1'`` (thin QR: no m x m factor): the same information
    (``(Pi H)'(Pi H) = (Q2' H)'(Q2' H)``, ``(Pi H)' Pi r = (Q2' H)' Q2' r``) and the same NIS
    under noise ``I``, so an update with them equals the textbook one, at a fraction of the
    cost. Rows of padding (zero in ``H_f``, ``H_x`` and ``r``) stay zero.

    Parameters
    ----------
    H_f : (F, m, 3), H_x : (F, m, k), r : (F, m), Q1 : :func:`column_space` of ``H_f`` if known

    Returns
    -------
    H_o : (F, m, k), r_o : (F, m), both with ``H_f' H_o = 0`` and ``H_f' r_o = 0``
    """
    Q1 = column_space(H_f) if Q1 is None else Q1
    return remove_column_space(Q1, H_x), remove_column_space(Q1, r[..., None])[..., 0]


def remove_column_space(Q1: NDArray, A: NDArray) -> NDArray:
    """(F, m, k) ``Pi A = A - Q1 (Q1' A)``: the rows ``A`` (F, m, k) with the feature's column
    space ``Q1`` (F, m, 3) taken out (:func:`project_out`)."""
    return A - Q1 @ (np.swapaxes(Q1, 1, 2) @ A)


def column_space(H_f: NDArray) -> NDArray:
    """(F, m, 3) ``Q1``, an orthonormal basis of the column space of ``H_f`` (F, m, 3) (thin QR)."""
    return np.linalg.qr(H_f, mode="reduced")[0]


def projected_covariance(H_x: NDArray, H: NDArray, Q1: NDArray, P_cc: NDArray, pos: NDArray) -> NDArray:
    """``S = Pi H P H' Pi + I`` (F, 3N, 3N), the covariance of the projected rows ``Pi H``
    (:func:`project_out`, ``Pi = I - Q1 Q1'``), without forming ``Pi H`` or ``H P`` against the
    whole window: ``H`` is block diagonal (each observation's rows against its own clone), so
    ``H P`` is ``H_x,i P[clone_i, :]`` per observation (a row gather of ``P``), ``G = (H P) H'``,
    then ``Pi G Pi``. The same matrix as ``(Pi H) P (Pi H)' + I`` in exact arithmetic.

    Parameters
    ----------
    H_x : (F, 3N, 6) each row against its own clone (:func:`feature_jacobians`), H : (F, 3N, 6C)
        the same rows against the clone block (:func:`clone_jacobian`), Q1 : (F, 3N, 3) the
        column space of ``H_f``, P_cc : (6C, 6C) the clone block's covariance, pos : (F, N)
        each observation's clone
    """
    F, m = H_x.shape[:2]
    N, k = m // 3, P_cc.shape[0]
    P_rows = P_cc.reshape(k // 6, 6, k)[pos]  # (F, N, 6, 6C): each observation's clone rows
    HP = (H_x.reshape(F, N, 3, 6) @ P_rows).reshape(F, m, k)  # H P
    G = HP @ np.swapaxes(H, 1, 2)  # H P H'
    Q1t = np.swapaxes(Q1, 1, 2)
    A = G - Q1 @ (Q1t @ G)  # Pi G
    S = A - (A @ Q1) @ Q1t  # Pi G Pi
    S[:, np.arange(m), np.arange(m)] += 1.0
    return S


def compress(H: NDArray, r: NDArray) -> tuple[NDArray, NDArray]:
    """Measurement compression: the update with ``(T, b)`` and noise ``I`` equals the one with
    ``(H, r)`` and noise ``I`` (the same information ``T'T = H'H`` and ``T'b = H'r``), in at most
    k rows. ``T`` and ``b`` are the first k rows of the triangular factor of ``[H r] = Q [T b; 0 c]``
    (QR without forming Q). H (m, k), r (m,) -> (min(m, k), k), (min(m, k),)."""
    m, k = H.shape
    if m <= k:
        return H, r
    R = scipy.linalg.qr(np.column_stack([H, r]), mode="r", overwrite_a=True, check_finite=False)[0]
    return R[:k, :k], R[:k, k]
