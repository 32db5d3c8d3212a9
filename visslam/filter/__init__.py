"""EKF components: motion model and prediction, stereo update, landmark initialization,
the joint SLAM state with marginalization, and the mode runners."""
