"""videodex.teleop: teleoperation from one camera, recording robot demos (issue 21, part 2).

`videodex teleop --source VIDEO|DEVICE --robot leap|gripper --backend sim|dry-run|xarm+leap|
xarm+gripper [--record DATASET]`: the operator's hand, seen by one RGB camera, drives the robot
live through the deployment's safety layer; demos between start and stop events are stored as
robot trajectories that `videodex train --finetune DATASET` learns from.

Modules:
- config: one dataclass per component (filters, wrist map, hand map, follower, gestures) and
  `TeleopConfig`; the defaults and why;
- source: frames from a video file or a live camera (newest frame only);
- filters: the causal One-Euro filter, the online gripper hysteresis;
- wrist: the wrist in the camera from one frame's keypoints, and its map to the robot wrist
  (anchor, scale, axes, workspace clip, re-anchoring after a lost hand);
- fingers: one frame's keypoints -> LEAP joints / gripper opening (the retargeting of
  `videodex.retarget`);
- pipeline: frame -> joint targets (detector, filters, retargeting, wrist map, IK);
- motion: the rate-limited command follower and the safety checks of every live command;
- demos: start / stop events (a still hand, or fixed segments), demo -> Trajectory -> store;
- video, report: the sim run's mp4, the frame logs, report.md and summary.json;
- session: `teleop(TeleopConfig, out_dir)`, the loop and its one stop path.
"""

from videodex.teleop.config import TeleopConfig, TeleopConfigError
from videodex.teleop.motion import CommandRefused
from videodex.teleop.session import TeleopResult, teleop

__all__ = ["CommandRefused", "TeleopConfig", "TeleopConfigError", "TeleopResult", "teleop"]
