"""Demonstration data without ROS: episode metadata and rosbag2 (mcap) episode bags.

See ssm_vla.data.bags for the bag layout and the reader API the dataset pipeline uses.
"""

from ssm_vla.data.bags import (
    BagError,
    Episode,
    EpisodeBagWriter,
    EpisodeSet,
    Recovery,
    TopicInfo,
    check_episode,
    load_typestore,
    make_qos,
    open_episode,
    open_episodes,
    read_sidecar,
    repair_episode,
)
from ssm_vla.data.episode_metadata import (
    CameraCalibration,
    EpisodeMetadata,
    MetadataError,
)

__all__ = [
    "BagError", "CameraCalibration", "Episode", "EpisodeBagWriter", "EpisodeMetadata", "EpisodeSet", "MetadataError",
    "Recovery", "TopicInfo", "check_episode", "load_typestore", "make_qos", "open_episode", "open_episodes",
    "read_sidecar", "repair_episode",
]
