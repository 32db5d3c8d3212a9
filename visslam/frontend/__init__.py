"""Stereo front end: images -> course-format feature tracks (``visslam track``).

Modules, one job each:

- ``params``: every setting and its default (no OpenCV import)
- ``images``: image-folder layouts (``left/ right/``, KITTI), reading, clear errors
- ``flow``: pyramidal Lucas-Kanade with a forward-backward check (OpenCV)
- ``detect``: Shi-Tomasi corners outside a mask around existing tracks
- ``stereo``: the right match of left points (row check, positive disparity, back check)
- ``ransac``: outlier rejection between consecutive left frames (fundamental matrix)
- ``tracks``: track state and bookkeeping -> sparse observations (one column per track)
- ``pipeline``: the per-frame step and the whole sequence
- ``output``: the course dataset written from the tracks (frames, ground truth, noise)
- ``truth``: ground-truth landmarks and outlier flags from rendered depth maps
- ``stats``: statistics of any course-format features array
"""
