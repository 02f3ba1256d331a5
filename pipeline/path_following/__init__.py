"""Segmentation-based path following (thesis chapter 4): frame in, (v, w) out.

:class:`PathFollower` runs horizon detection, median blur, segmentation (graph-based or
Quick shift), segment Gaussian models, the ROI path model, classification, contour
extraction and the control law; :class:`PathFollowerConfig` holds every threshold, one
small config per stage (:mod:`exanav.pipeline.path_following.config`).
:class:`PathNavigator` (built by :func:`make_path_navigator`) is the follower in closed
loop: the control law on a look-ahead band with the robot profile's gains, behind the
path-acquisition scan.
"""

from exanav.pipeline.path_following.config import PathFollowerConfig
from exanav.pipeline.path_following.follower import STAGES, PathFollower, PathResult
from exanav.pipeline.path_following.navigator import PathNavigator, make_path_navigator

__all__ = [
    "STAGES",
    "PathFollower",
    "PathFollowerConfig",
    "PathNavigator",
    "PathResult",
    "make_path_navigator",
]
