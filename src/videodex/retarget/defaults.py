"""The clip pipeline's defaults, in one light module (no numpy): the config dataclasses
(`pipeline_clip.ClipPipelineConfig`, `wrist.WristConfig`), `videodex retarget`'s options and the
experiments' recipes all read them from here, and a test checks the README states the same.

Measured on the demo's pick corpus against ground truth (40 clips, median wrist error): scale
fixed with a 3 Hz cutoff 124 mm, imu / 3 Hz 59 mm, imu / 1 Hz 51 mm; the 1 Hz paths also match
the robot demos' length and jerk. Gravity: vanishing points need nothing beyond the video, so
they work on any clip; the experiments' synthetic clips carry a depth map and use `surface`
(the paper's choice), which a video without a depth sidecar cannot.
"""

GRAVITY = "vanishing"  # geometry.gravity.GravityMethod
METRIC_SCALE = "imu"  # geometry.scale.ScaleMethod: the GoPro's accelerometer
CUTOFF_HZ = 1.0  # zero-phase low-pass on the resampled wrist path
