"""Pure maths: SO(3)/SE(3) Lie groups and the rectified stereo camera model."""
