"""videodex.video: long videos and their annotations in, decoded clips out.

clips      the `Clip` record every dataset fills; per-task counts, duration histograms
epic       EPIC-KITCHENS-100 annotation files (segments, verb / noun classes, video info)
tasks      the configurable mapping from the paper's seven tasks to verb / noun classes
lookup     video id -> file (EPIC `P01/videos/P01_11.MP4` layout or flat folders)
decode     PyAV decoding: frame-accurate windows, subsampling, resizing, typed errors
encode     the one video writer (overlays, test videos, synthetic corpora with telemetry,
           LeRobot files); testvideo: frames that carry their index
errors     `VideoError` (any video that cannot be read or written), `VideoWriteError`
telemetry  GoPro IMU samples aligned to frame times (reading: gopro, gpmf)
images     still images in and out
"""

from videodex.video.errors import VideoError, VideoWriteError

__all__ = ["VideoError", "VideoWriteError"]
