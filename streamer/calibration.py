"""Camera calibration: the public entry points (implementation in :mod:`streamer.calib`).

Pipeline: :class:`BoardSpec` (ChArUco or chessboard) → :class:`BoardDetector` per image →
:func:`calibrate_rig` (per-camera ``calibrateCamera`` with outlier-view rejection, pairwise
``stereoCalibrate`` with fixed intrinsics, chaining from camera 0 along the pairs that share
most views, then by default one bundle adjustment of all cameras' intrinsics and poses and
all board poses, after dropping views that contradict the chained rig) → ``list[Camera]`` written with
:func:`streamer.camera.save_calibration`. The world frame is camera 0's unless ``world`` says
otherwise (``camera0-level`` or ``board:FRAME`` for z-up; see :mod:`streamer.calib.rig`).
"""
from .calib import *  # noqa: F401,F403
from .calib import __all__  # noqa: F401
