"""Camera calibration from ChArUco boards and chessboards."""
from streamer.calib.board import BoardSpec, board_from_dict, load_board
from streamer.calib.detect import BoardDetector, Detection
from streamer.calib.rig import RigResult, board_pose, calibrate_rig
from streamer.calib.solve import MODELS, CalibrationError, Intrinsics, PairResult, calibrate_intrinsics, stereo_pair

__all__ = [
           "MODELS",
           "BoardDetector",
           "BoardSpec",
           "CalibrationError",
           "Detection",
           "Intrinsics",
           "PairResult",
           "RigResult",
           "board_from_dict",
           "board_pose",
           "calibrate_intrinsics",
           "calibrate_rig",
           "load_board",
           "stereo_pair",
]
