"""MCAP recordings (ROS 2 / Foxglove): ``open(path)`` to read frames and camera calibrations,
``Writer(path)`` to write frames and JSON messages.

    rec = vservo.mcap.open("run.mcap")
    for image, stamp_ns, topic in rec.frames("/head_left/image_raw"):
        ...
    info = rec.camera_info()       # dict with "k", "d", "camera": vservo.Camera, ...

Frames come as new ``uint8`` arrays (``H x W`` or ``H x W x 3``); 16-bit images are reduced to
their high byte and Bayer mosaics demosaiced, as ``vservo track --mcap`` reads them.
"""

from ._native import Frames, Recording, Writer
from ._native import mcap_open as open  # noqa: A001 (vservo.mcap.open is the API)

__all__ = ["Frames", "Recording", "Writer", "open"]
