"""The ROS topics thermomap reads and publishes by default, and the default scale of their 16-bit images.

No imports: the command line reads these while it builds its ``--help``.
"""

__all__ = [
    "CORRECTED_IMAGE_TOPIC",
    "DEFAULT_CLOUD_TOPIC",
    "DEFAULT_IMAGE_TOPIC",
    "DEFAULT_KELVIN_PER_COUNT",
    "INTENSITY_CLOUD_TOPIC",
    "REFLECTION_MASK_TOPIC",
    "RGB_CLOUD_TOPIC",
]

DEFAULT_IMAGE_TOPIC = "/camnode/image_raw"
"""Thermal images, ``sensor_msgs/Image`` (mono16 counts or 32FC1 kelvin)."""
DEFAULT_CLOUD_TOPIC = "/velodyne_points"
"""LiDAR clouds, ``sensor_msgs/PointCloud2``."""
DEFAULT_KELVIN_PER_COUNT = 0.01
"""kelvin per count of ``mono16`` thermal images (FLIR's high-resolution TLinear); every command can override it."""
RGB_CLOUD_TOPIC = "/pointcloud_rgb"
"""Mapped clouds in false colour, ``x y z rgb``."""
INTENSITY_CLOUD_TOPIC = "/pointcloud_intensity"
"""Mapped clouds with ``intensity`` = temperature in kelvin."""
CORRECTED_IMAGE_TOPIC = "/camnode/image_corrected"
"""Thermal images with the reflections removed."""
REFLECTION_MASK_TOPIC = "/camnode/reflection_mask"
"""Where reflections were found, mono8."""
