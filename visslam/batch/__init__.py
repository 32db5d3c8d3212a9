"""Batch MAP reference: every pose and landmark solved at once with GTSAM (``visslam smooth``).

- :mod:`~visslam.batch.stereo3`: the 3-row stereo measurement ``[uL, uR, v]`` the factors
  use, with residuals and Jacobians in numpy (gating, landmark refinement);
- :mod:`~visslam.batch.landmarks`: landmark initialization with the poses held fixed;
- :mod:`~visslam.batch.graph`: the GTSAM factor graph (priors, between, stereo factors);
- :mod:`~visslam.batch.solve`: Levenberg-Marquardt with the iterated chi-square gate, marginals;
- :mod:`~visslam.batch.smoother`: the whole pipeline from a dataset to a FilterResult.

Only :mod:`graph`, :mod:`solve` and :mod:`smoother` import ``gtsam`` (the optional extra
``[batch]``); :func:`visslam.batch.gtsam_module.require_gtsam` says how to install it.
"""
