"""Rendered rectified stereo images (and depth) of a scenario's ground truth (``simgen render``).

``scene`` builds textured geometry (scene mesh + ground), ``raycast`` finds first hits,
``texture`` and ``shade`` turn hits into grey levels, ``frame`` renders one pair in memory,
``writer`` writes the image folder, ``sequence`` drives a whole rendering.
"""
