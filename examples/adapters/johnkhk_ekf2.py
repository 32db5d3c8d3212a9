"""Adapter: the ``ekf2`` class of github.com/Johnkhk/Extended-Kalman-Filter-SLAM (code/ekf_slam.py,
a student's ECE276A project, not part of this repository) under ``visslam montecarlo --command``.
Usage: python johnkhk_ekf2.py STUDENT_CODE_DIR {input} {output} [matched] (docs/testing-your-filter.md)."""
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from ekf_slam import ekf2  # noqa: E402 -- the student's code, unchanged
from visslam.io.estimate import Estimate, write_estimate  # noqa: E402

d = np.load(sys.argv[2])
t, f, v, w = d["time_stamps"][0], d["features"], d["linear_velocity"], d["angular_velocity"]
e, M = ekf2(f.shape[1], d["K"], float(d["b"]), d["imu_T_cam"]), f.shape[1]
if sys.argv[4:] == ["matched"]:  # the file's noise and the known first pose, not the student's W, V and prior
    e.W = np.diag(np.r_[d["noise_sigma_angular_velocity"], d["noise_sigma_linear_velocity"]] ** 2) * np.diff(t).mean() ** 2
    e.V, e.COMBOsig[:6, :6] = np.diag(d["noise_sigma_pixel"] ** 2), 0.0
T, P = [e.IMUpose.copy()], [e.COMBOsig[:6, :6].copy()]
for k in range(1, t.size):  # the twist of frame k-1 moves frame k-1 to k (the dataset's convention)
    e.predict(w[:, k - 1], v[:, k - 1], t[k] - t[k - 1]), e.update(f[:, :, k])
    T.append(e.IMUpose.copy()), P.append(e.COMBOsig[:6, :6].copy())
C, seen = np.array([e.COMBOsig[6 + 3 * j:9 + 3 * j, 6 + 3 * j:9 + 3 * j] for j in range(M)]), e.initializedAlready
write_estimate(sys.argv[3], Estimate(t, np.stack(T, -1), np.stack(P, -1), "right-wv",  # its xi is [w; v]
                                     m_world=np.where(seen[:, None], e.LMpose, np.nan),
                                     landmark_covariance=np.where(seen[:, None, None], C, np.nan)))
