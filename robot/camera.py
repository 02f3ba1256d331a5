"""Frame sources for a real robot's plant: a camera device, a video file, an image folder.

Each source gives RGB frames (H, W, 3) uint8 from :meth:`read`, or None when it has no
frame (a camera that dropped one, the end of a video or folder), which the run loop
treats as stale input. Arguments are checked before OpenCV sees them: OpenCV crashes
on some (a negative camera index) and says nothing useful on others.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

__all__ = [
    "IMAGE_SUFFIXES",
    "CameraSource",
    "FrameSource",
    "ImageFolderSource",
    "VideoSource",
    "open_frames",
]

_log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")


@runtime_checkable
class FrameSource(Protocol):
    """Anything that gives RGB frames: ``read() -> ndarray | None`` and ``close()``."""

    def read(self) -> np.ndarray | None:
        """Return the next RGB frame (H, W, 3) uint8, or None when there is none."""
        ...

    def close(self) -> None:
        """Release the device or file."""
        ...


def _to_rgb(bgr: np.ndarray) -> np.ndarray:
    if bgr.ndim == 2:
        return cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class _Capture:
    """Frames from a ``cv2.VideoCapture``."""

    def __init__(self, capture: cv2.VideoCapture) -> None:
        self.capture = capture
        self.frames = 0

    def read(self) -> np.ndarray | None:
        """Return the next RGB frame, or None when the capture gives none."""
        ok, bgr = self.capture.read()
        if not ok or bgr is None:
            return None
        self.frames += 1
        return _to_rgb(bgr)

    def close(self) -> None:
        """Release the capture."""
        self.capture.release()


class CameraSource(_Capture):
    """Frames from a camera device (``cv2.VideoCapture(index)``).

    Parameters
    ----------
    index : int
        Camera index, >= 0 (0 is the first camera).
    """

    def __init__(self, index: int) -> None:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"index={index!r} must be a camera index >= 0 (0 is the first camera)")
        capture = cv2.VideoCapture(int(index))
        if not capture.isOpened():
            capture.release()
            raise OSError(f"camera index={index}: cannot open the camera; check the index")
        self.index = int(index)
        super().__init__(capture)


class VideoSource(_Capture):
    """Frames from a video file, in order; None after the last one.

    Parameters
    ----------
    path : str or Path
        A video file OpenCV can decode (MJPG .avi, .mp4, ...).
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path={str(path)!r} is not a video file; check the path")
        capture = cv2.VideoCapture(str(path))
        if not capture.isOpened():
            capture.release()
            raise ValueError(f"path={str(path)!r}: OpenCV cannot decode this video")
        self.path = path
        super().__init__(capture)


class ImageFolderSource:
    """Frames from the image files of a folder, in sorted name order; None after the last.

    Parameters
    ----------
    folder : str or Path
        A folder holding image files (:data:`IMAGE_SUFFIXES`, any case).

    Attributes
    ----------
    paths : list of Path
        The images, sorted by name.
    """

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        if not folder.is_dir():
            raise ValueError(f"folder={str(folder)!r} is not a folder; check the path")
        self.paths = sorted(p for p in folder.iterdir()
                            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise ValueError(
                f"folder={str(folder)!r} holds no image files ({', '.join(IMAGE_SUFFIXES)})"
            )
        self.folder = folder
        self.frames = 0

    def read(self) -> np.ndarray | None:
        """Return the next image as RGB, or None after the last.

        Raises
        ------
        OSError
            If an image file cannot be decoded (the run loop counts it as stale).
        """
        if self.frames >= len(self.paths):
            return None
        path = self.paths[self.frames]
        self.frames += 1
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot decode the image {path}")
        return _to_rgb(bgr)

    def close(self) -> None:
        """Nothing is held open."""


def open_frames(
    camera: int | None = None,
    video: str | Path | None = None,
    images: str | Path | None = None,
) -> FrameSource:
    """Open the one frame source given: a camera index, a video file or an image folder.

    Raises
    ------
    ValueError
        If not exactly one is given, or the one given is invalid.
    """
    given = [name for name, v in (("camera", camera), ("video", video), ("images", images))
             if v is not None]
    if len(given) != 1:
        raise ValueError(
            f"give exactly one frame source of camera, video, images (got {given or 'none'})"
        )
    if camera is not None:
        return CameraSource(camera)
    if video is not None:
        return VideoSource(video)
    assert images is not None
    return ImageFolderSource(images)
