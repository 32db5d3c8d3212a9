"""visslam: EKF stereo visual-inertial SLAM on SE(3), with evaluation and consistency checks.

Layers: ``core`` (pure maths: Lie groups, stereo model), ``io`` (dataset files),
``filter`` (EKF components), ``eval`` (metrics, consistency), ``cli`` (thin commands).
"""

__version__ = "0.1.0"
