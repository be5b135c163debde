"""Event recording files in: one reader per format family, `open_recording` picks it.

`open_recording(path, sensor_size=None) -> Recording` (`.format`, `.sensor_size` (H, W),
`.path`, `.chunks(max_events)` -> EVENT_DTYPE chunks, time non-decreasing, bounded memory);
`read_events(path, sensor_size, t_start_us, t_end_us) -> (events, (H, W))`. Formats and
their polarity / time conventions: each reader's module docstring and docs/recordings.md.
Heavy dependencies (faery, dv-processing, h5py, scipy) are imported by the reader that needs them.
"""

from emotive_core.recordings.base import (
    MissingSensorSizeError,
    Recording,
    RecordingError,
    RecordingFormatError,
    TruncatedRecordingError,
    UnknownFormatError,
    parse_sensor_size,
    split_recording_spec,
)
from emotive_core.recordings.registry import FORMATS, detect_format, open_recording, read_events

__all__ = [
    "FORMATS",
    "MissingSensorSizeError",
    "Recording",
    "RecordingError",
    "RecordingFormatError",
    "TruncatedRecordingError",
    "UnknownFormatError",
    "detect_format",
    "open_recording",
    "parse_sensor_size",
    "split_recording_spec",
    "read_events",
]
