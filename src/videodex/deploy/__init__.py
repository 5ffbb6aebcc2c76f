"""videodex.deploy: run a policy open-loop on the xArm6 + LEAP Hand / gripper, or the simulator,
through one robot interface and an always-on safety layer.

Modules:
- interface: `Robot` (arm joint / pose commands, hand commands, state read-back, check, stop),
  `Backend` (sim | xarm+leap | xarm+gripper | dry-run), `DriverError`;
- xarm / leap: the drivers (xarm-python-sdk, dynamixel-sdk Protocol 2.0); robots: the real
  composite and the dry-run logger; sim_robot: the MuJoCo backend;
- safety: limits, collision checking, the per-command step bound, typed violations; planner:
  trajectory -> checked plan -> checked commands at the control rate;
- watchdog: run-time checks of the feedback (finite, fresh, tracking) and of the loop's timing;
  guard: the safe stop on every signal, a lost terminal and a stuck tick;
- camera, rate, preview, record; executor: `deploy(predictor, DeployConfig, out_dir)`.

The fakes of the two SDKs that the tests drive the drivers through live in `tests/fakes/`
(`--backend dry-run` and `sim` are the rehearsals a user runs); `tests/fakes/sdk_interfaces.py`
records the real SDK signatures they are held to.
"""

from videodex.deploy.interface import Backend, DeployError, DriverError, Robot, RobotState

__all__ = ["Backend", "DeployError", "DriverError", "Robot", "RobotState"]
