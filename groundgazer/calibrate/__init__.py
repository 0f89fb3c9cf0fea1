"""Calibration: camera intrinsics from chessboard photos (``intrinsics``) and the camera's view of the floor (``topdown``)."""
