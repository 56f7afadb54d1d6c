"""trifocal_servo: write a process of a trifocal-servo run in Python.

- :mod:`trifocal_servo.msgs`: the messages as ctypes structures (``type_name()``, sizes and
  offsets of the Rust types, ``FeatureFrame.push``);
- :mod:`trifocal_servo.topics`: topic and event names and their settings;
- :mod:`trifocal_servo.ipc`: the launcher's arguments, the run's iceoryx2 config, a node, a
  camera's ports (needs the ``iceoryx2`` wheel of the Rust side's version, 0.10.0);
- :mod:`trifocal_servo.scene`: the synthetic camera's scene and models, to simulate a camera;
- :mod:`trifocal_servo.png` and :mod:`trifocal_servo.recording`: 8-bit PNG images (zlib only)
  and recorded image folders (``frames.csv`` or ``*.png``, ``teach/target.png``), for an image
  camera that plays a recording;
- ``python -m trifocal_servo.check``: this package against ``trifocal-servo contract``.
"""

from . import msgs, topics
from .msgs import MAX_FEATURES, FeatureFrame, GroundTruthPose, TargetView, monotonic_ns

__version__ = "0.1.0"
__all__ = [
    "MAX_FEATURES",
    "FeatureFrame",
    "GroundTruthPose",
    "TargetView",
    "monotonic_ns",
    "msgs",
    "topics",
]
