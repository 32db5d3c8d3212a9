"""A BROKEN copy of ekf.py (one line differs: the sign in F) that the same test must catch.

(a) IMU localization by EKF prediction: mu <- mu exp(tau u^), Sigma <- F Sigma F^T + W with
    F = exp(-tau u_curlyhat), u = [v; w] (right perturbation world_T_imu = mu exp(xi^)).
(b) Landmark mapping by EKF update with the poses given: z = M pi(cam_T_imu world_T_imu^-1 m).
Arrays in the course's layout: t (1, N), features (4, M, N) with -1 where unobserved,
velocities (3, N), poses (4, 4, N). Nothing here knows about visslam.
"""

import numpy as np
from scipy.linalg import expm


def hat(w):  # so(3)
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def twist_hat(u):  # u^ in se(3), u = [v; w]
    return np.block([[hat(u[3:]), u[:3, None]], [np.zeros((1, 4))]])


def curly_hat(u):  # u_curlyhat in ad(se(3))
    return np.block([[hat(u[3:]), hat(u[:3])], [np.zeros((3, 3)), hat(u[3:])]])


def imu_prediction(t, linear_velocity, angular_velocity, W):
    """Poses (4, 4, N) and their covariances (6, 6, N); W (6, 6) is the noise of tau u."""
    N = t.shape[1]
    mu, Sigma = np.zeros((4, 4, N)), np.zeros((6, 6, N))
    mu[:, :, 0] = np.eye(4)
    for k in range(N - 1):
        tau = t[0, k + 1] - t[0, k]
        u = np.concatenate([linear_velocity[:, k], angular_velocity[:, k]])
        F = expm(tau * curly_hat(u))  # BUG: the sign of the exponent (F is exp(-tau u_curlyhat))
        mu[:, :, k + 1] = mu[:, :, k] @ expm(tau * twist_hat(u))
        Sigma[:, :, k + 1] = F @ Sigma[:, :, k] @ F.T + W
    return mu, Sigma


def landmark_mapping(features, world_T_imu, K, b, imu_T_cam, V):
    """Landmarks (3, M), covariances (3, 3, M) (NaN where never seen) and the NIS of each update."""
    Ms = np.array([[K[0, 0], 0, K[0, 2], 0], [0, K[1, 1], K[1, 2], 0],
                   [K[0, 0], 0, K[0, 2], -K[0, 0] * b], [0, K[1, 1], K[1, 2], 0]])
    P = np.eye(3, 4)
    n_landmarks = features.shape[1]
    m, Sigma = np.full((3, n_landmarks), np.nan), np.full((3, 3, n_landmarks), np.nan)
    nis = []
    for k in range(features.shape[2]):
        cam_T_world = np.linalg.inv(imu_T_cam) @ np.linalg.inv(world_T_imu[:, :, k])
        for j in np.flatnonzero(np.all(features[:, :, k] != -1, axis=0)):
            z = features[:, j, k]
            if np.isnan(m[0, j]):  # first sighting: stereo triangulation (v from both images)
                depth = K[0, 0] * b / (z[0] - z[2])
                q = depth * np.linalg.inv(K) @ np.array([z[0], 0.5 * (z[1] + z[3]), 1.0])
                m[:, j] = (np.linalg.inv(cam_T_world) @ np.append(q, 1.0))[:3]
            q = cam_T_world @ np.append(m[:, j], 1.0)
            dpi = np.array([[1, 0, -q[0] / q[2], 0], [0, 1, -q[1] / q[2], 0],
                            [0, 0, 0, 0], [0, 0, -q[3] / q[2], 1]]) / q[2]
            H = Ms @ dpi @ cam_T_world @ P.T
            if np.isnan(Sigma[0, 0, j]):  # its covariance: the information of this one sighting
                Sigma[:, :, j] = np.linalg.inv(H.T @ np.linalg.inv(V) @ H)
                continue
            r = z - Ms @ (q / q[2])
            S = H @ Sigma[:, :, j] @ H.T + V
            Kg = Sigma[:, :, j] @ H.T @ np.linalg.inv(S)
            m[:, j] += Kg @ r
            Sigma[:, :, j] -= Kg @ S @ Kg.T  # = (I - K H) Sigma, in a form that stays symmetric
            nis.append(r @ np.linalg.solve(S, r))
    return m, Sigma, np.array(nis)
