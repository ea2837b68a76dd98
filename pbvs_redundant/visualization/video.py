"""``camera.mp4``: what the rendered camera saw, the detected corners drawn.

The frames are the JPEG images the rendered view kept (``RenderedView(keep_frames=True)``),
written by OpenCV's video writer (MPEG-4 part 2, ``mp4v``, which the opencv-python wheels
carry) at the camera's rate, under a temporary name first so that a crash leaves no file
that looks complete.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ..exceptions import ResultError

__all__ = ["VIDEO_NAME", "write_video"]

#: The file ``run --video`` writes into the result folder.
VIDEO_NAME = "camera.mp4"
#: OpenCV's four-character code of the codec.
FOURCC = "mp4v"


def write_video(frames: Sequence[bytes], path: str, fps: float) -> str:
    """Write the JPEG ``frames`` as an MP4 video at ``fps`` frames per second; returns ``path``."""
    import cv2

    if not frames:
        raise ResultError(f"{path}: no camera image was rendered, so there is no video to write")
    first = cv2.imdecode(np.frombuffer(frames[0], np.uint8), cv2.IMREAD_COLOR)
    height, width = first.shape[:2]
    folder, name = os.path.split(os.path.abspath(path))
    partial = os.path.join(folder, f".{name}.partial.mp4")
    writer = cv2.VideoWriter(partial, cv2.VideoWriter_fourcc(*FOURCC), float(fps), (width, height))
    if not writer.isOpened():
        raise ResultError(f"{path}: OpenCV cannot open an {FOURCC} video writer here")
    try:
        for frame in frames:
            writer.write(cv2.imdecode(np.frombuffer(frame, np.uint8), cv2.IMREAD_COLOR))
    finally:
        writer.release()
    os.replace(partial, path)
    return path
