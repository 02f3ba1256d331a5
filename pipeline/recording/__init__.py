"""Recordings ROS 2 tools can open, and offline replay (see docs/RECORDING.md).

- :class:`McapRecorder`: a sink of :func:`exanav.pipeline.runner.run` writing MCAP with
  ``sensor_msgs/msg/CompressedImage``, ``nav_msgs/msg/Odometry``,
  ``geometry_msgs/msg/Twist`` and a JSON status channel, in chunks that survive a kill.
- :func:`read_recording`: an MCAP file or a rosbag2 folder into time-ordered samples.
- :class:`RecordingPlant`: a recording played as a plant, open loop.
- :class:`Topics`: the channels' names.
"""

from exanav.pipeline.recording.channels import STATUS_SCHEMA, Topics
from exanav.pipeline.recording.player import RecordingPlant
from exanav.pipeline.recording.reader import Recording, RecordingError, read_recording
from exanav.pipeline.recording.recorder import IMAGE_FORMATS, McapRecorder

__all__ = [
    "IMAGE_FORMATS",
    "STATUS_SCHEMA",
    "McapRecorder",
    "Recording",
    "RecordingError",
    "RecordingPlant",
    "Topics",
    "read_recording",
]
