"""Scene logs on disk: MCAP writer and reader (Foxglove and ROS 2 layouts), typed errors.

- `mcap_writer.SceneLogWriter`: stream a scene (poses, sweeps, GT map, scene-info) to MCAP.
- `mcap_reader.SceneLogReader`: read poses, sweeps (in base_link), camera images and
  calibrations, and the GT map back; a facade over `layout` (channels, topic choice),
  `decode` (messages into our types) and `transforms` (pose track, static frames).
- `errors`: SceneLogError and its subclasses, raised for every bad input, and `reading`, the
  wrapper that maps a parser's exception to one of them.

Logs made from a source (a simulated drive, an AV2 log) live above, in `autolabel.logs`.
"""

from autolabel.io.errors import (
    CorruptLogError,
    ImageDecodeError,
    MissingCalibrationError,
    MissingTopicError,
    MissingTransformError,
    NoPointCloudError,
    NoPosesError,
    PointCloudFormatError,
    SceneLogError,
    UnknownSchemaError,
)
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.io.mcap_writer import SceneLogWriter

__all__ = [
    "CorruptLogError",
    "ImageDecodeError",
    "MissingCalibrationError",
    "MissingTopicError",
    "MissingTransformError",
    "NoPointCloudError",
    "NoPosesError",
    "PointCloudFormatError",
    "SceneLogError",
    "SceneLogReader",
    "SceneLogWriter",
    "UnknownSchemaError",
]
