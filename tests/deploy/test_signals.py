"""The safe stop on every signal and on the loss of the terminal, on the fakes: a signal sent
mid-trajectory (inside a tick's I/O, or while the loop sleeps) stops the arm (set_state(4), no
servo command after it), holds the hand (torque on, goals at the last command), writes the
report naming the signal, and restores the process's handlers. The subprocess tests run a real
deployment process against the fakes and kill it (SIGTERM, SIGHUP) or close its terminal."""

from __future__ import annotations

import json
import os
import pty
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fakes.fake_xarm import FakeXArmAPI
from videodex.deploy import leap
from videodex.deploy.executor import deploy
from videodex.deploy.guard import STOP_SIGNALS, Interrupted, StopGuard
from videodex.deploy.planner import Kinematics
from videodex.deploy.safety import SafetyLimits
from videodex.policy.predictor import PolicyPredictor

SIGNALS = [
    signal.SIGTERM,
    signal.SIGHUP,
    signal.SIGINT,
    signal.SIGQUIT,
    signal.SIGPIPE,
    signal.SIGTSTP,
    signal.SIGUSR1,
]
HOME = Kinematics("leap", SafetyLimits()).home_q


def _kill(sig: int) -> None:
    """Send `sig` to this process, only if a guard handles it (never kill the test run)."""
    handler = signal.getsignal(sig)
    if not callable(handler) or handler is signal.default_int_handler:
        raise AssertionError(f"{signal.Signals(sig).name} is not handled: not sending it")
    os.kill(os.getpid(), sig)


class SignalInTick(FakeXArmAPI):
    """Raises `sig` from inside the `at`-th servo command: mid-I/O of a tick."""

    def __init__(self, sig: int, at: int) -> None:
        super().__init__(q0=HOME)
        self.sig, self.at = sig, at

    def set_servo_angle_j(self, angles, *a, **kw):
        code = super().set_servo_angle_j(angles, *a, **kw)
        if self.servo_commands == self.at:
            _kill(self.sig)
        return code


def _assert_safe_stop(api, bus, out: Path, name: str, n_total: int) -> None:
    names = api.names()
    servo = [i for i, n in enumerate(names) if n == "set_servo_angle_j"]
    stops = [i for i, c in enumerate(api.calls) if c.name == "set_state" and c.args == (4,)]
    assert stops and stops[0] > servo[-1]  # stopped, and nothing was sent after the stop
    assert 0 < len(servo) < n_total  # mid-trajectory
    assert api.state == 4
    torque = [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()]
    assert torque == [1] * 16  # the hand holds
    cmd_hand = np.load(out / "recording.npz")["cmd_hand"]
    goals = [m.get(leap.ADDR_GOAL_POSITION) for m in bus.motors.values()]
    assert goals == leap.joint_to_ticks(cmd_hand[-1]).tolist()  # at the last commanded target
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "aborted"
    assert summary["stop"]["signal"] == name and name in summary["reason"]
    report = (out / "report.md").read_text()
    assert f"stopped by {name}" in report and "hand: held at its last target" in report


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_a_signal_inside_a_tick_stops_the_arm_and_holds_the_hand(
    sig, leap_rig, tiny_ckpt, tmp_path
):
    before = signal.getsignal(sig)
    api, bus, robot, cfg = leap_rig(SignalInTick(sig, at=10))
    name = signal.Signals(sig).name
    with pytest.raises(Interrupted, match=f"stopped by {name}") as info:
        deploy(PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), cfg, tmp_path, robot=robot)
    assert info.value.exit_code == 128 + sig
    assert sum(n == "set_servo_angle_j" for n in api.names()) == 10  # the tick was finished
    _assert_safe_stop(api, bus, tmp_path, name, 51)
    assert signal.getsignal(sig) is before  # the process's own handler is back


def test_a_signal_while_the_loop_sleeps_stops_at_once(leap_rig, tiny_ckpt, tmp_path):
    api, bus, robot, cfg = leap_rig(duration=2.0)

    def sender():
        while api.servo_commands < 10:
            time.sleep(0.001)
        _kill(signal.SIGTERM)

    threading.Thread(target=sender, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(Interrupted, match="SIGTERM"):
        deploy(PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), cfg, tmp_path, robot=robot)
    assert time.monotonic() - t0 < 1.5  # not the 2 s of the plan
    _assert_safe_stop(api, bus, tmp_path, "SIGTERM", 101)


def test_a_second_signal_cannot_abort_the_stop(leap_rig, tiny_ckpt, tmp_path):
    class SignalInStop(SignalInTick):
        def set_state(self, state=0):
            if state == 4:
                _kill(signal.SIGINT)  # Ctrl-C again while stopping
            return super().set_state(state)

    api, bus, robot, cfg = leap_rig(SignalInStop(signal.SIGTERM, at=5))
    with pytest.raises(Interrupted, match="SIGTERM"):
        deploy(PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), cfg, tmp_path, robot=robot)
    _assert_safe_stop(api, bus, tmp_path, "SIGTERM", 51)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop"]["signals_received"][:2] == ["SIGTERM", "SIGINT"]


def test_a_lost_terminal_stops_the_arm_and_holds_the_hand(leap_rig, tiny_ckpt, tmp_path):
    master, slave = pty.openpty()
    api, bus, robot, cfg = leap_rig(duration=2.0)

    def hang_up():
        while api.servo_commands < 10:
            time.sleep(0.001)
        os.close(master)  # the terminal goes away

    threading.Thread(target=hang_up, daemon=True).start()
    guard = StopGuard(watch=[(slave, "the test terminal")])
    try:
        with pytest.raises(Interrupted, match="the test terminal hung up"):
            deploy(
                PolicyPredictor.load(tiny_ckpt("leap"), "cpu"),
                cfg,
                tmp_path,
                robot=robot,
                guard=guard,
            )
    finally:
        os.close(slave)
    names = api.names()
    assert names.count("set_servo_angle_j") < 101 and api.state == 4
    assert [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()] == [1] * 16
    assert "terminal lost" in (tmp_path / "report.md").read_text()


def test_the_guard_covers_the_terminating_signals():
    names = {signal.Signals(s).name for s in STOP_SIGNALS}
    assert {"SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGPIPE", "SIGTSTP"} <= names
    assert not names & {"SIGKILL", "SIGSTOP", "SIGCHLD", "SIGWINCH", "SIGSEGV"}
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    with StopGuard(watch=[]) as g:
        assert g.active and all(callable(signal.getsignal(s)) for s in STOP_SIGNALS)
        with pytest.raises(Interrupted, match="SIGUSR2"):
            _kill(signal.SIGUSR2)
        _kill(signal.SIGUSR2)  # tripped: recorded only
        assert g.received == ["SIGUSR2", "SIGUSR2"]
    assert {s: signal.getsignal(s) for s in STOP_SIGNALS} == before


def test_the_loop_timer_abandons_a_blocked_tick():
    from videodex.deploy.safety import LoopLateViolation

    with StopGuard(watch=[]) as g:
        g.arm_timer(0.05, step=7)
        t0 = time.monotonic()
        with pytest.raises(LoopLateViolation, match="step 7: control loop"), g.io():
            time.sleep(2.0)  # a read that does not come back
        assert time.monotonic() - t0 < 1.0
    with StopGuard(watch=[]) as g:
        g.arm_timer(0.05, step=8)
        g.disarm_timer()
        time.sleep(0.1)  # disarmed: nothing fires


FAKES_ROOT = Path(__file__).resolve().parents[1]  # tests/: the script imports tests/fakes
SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    import numpy as np
    from videodex.deploy import leap
    from videodex.deploy.executor import DeployConfig, deploy
    from fakes.fake_dynamixel import FakeBus, FakePortHandler
    from fakes.fake_xarm import FakeXArmAPI
    from videodex.deploy.leap import LeapConfig, LeapHand
    from videodex.deploy.planner import Kinematics
    from videodex.deploy.robots import XArmRobot
    from videodex.deploy.safety import SafetyLimits
    from videodex.deploy.xarm import XArm, XArmConfig
    from videodex.policy.predictor import PolicyPredictor
    from videodex.robots.assembly import hand_open
    from videodex.video.images import write_image

    ckpt, out, tty = sys.argv[1], sys.argv[2], sys.argv[3]
    if tty != "-":
        os.close(os.open(tty, os.O_RDWR))  # a session leader opening a tty: its terminal now

    class Api(FakeXArmAPI):
        def set_servo_angle_j(self, angles, *a, **kw):
            code = super().set_servo_angle_j(angles, *a, **kw)
            if self.servo_commands == 5:
                print("moving", flush=True)
            return code

    kin = Kinematics("leap", SafetyLimits())
    api, bus = Api(q0=kin.home_q), FakeBus()
    for i, q in enumerate(hand_open("leap")):
        bus.motors[i].set(leap.ADDR_PRESENT_POSITION, int(leap.joint_to_ticks(q)))
    robot = XArmRobot(XArm(api, XArmConfig(settle_s=0.0)), LeapHand(LeapConfig(), FakePortHandler(bus)))
    write_image(out + "/first.png", np.full((64, 80, 3), 120, np.uint8))
    cfg = DeployConfig(backend="xarm+leap", camera=out + "/first.png", confirm=True, duration=20.0,
                       settle=0.0, preview_video=False, plots=False,
                       limits=SafetyLimits(max_loop_lateness_s=1.0))
    code = 0
    try:
        deploy(PolicyPredictor.load(ckpt, "cpu"), cfg, out, robot=robot)
    except Exception as exc:  # Interrupted: exit as the CLI does
        code = getattr(exc, "exit_code", 1)
    finally:
        fakes = {"calls": [[c.name, list(c.args)] for c in api.calls], "state": api.state,
                 "torque": [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()]}
        with open(out + "/fakes.json", "w") as f:
            json.dump(fakes, f)
    sys.exit(code)
    """
)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGHUP", "terminal closed"])
def test_a_deploy_process_killed_or_cut_off_stops_the_robot(how, tiny_ckpt, tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    out = tmp_path / "run"
    out.mkdir()
    master = slave = None
    tty = "-"
    if how == "terminal closed":
        master, slave = pty.openpty()
        tty = os.ttyname(slave)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tiny_ckpt("leap")), str(out), tty],
        stdin=slave if slave is not None else subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={
            **os.environ,
            "PYTHONPATH": os.pathsep.join(
                filter(None, [str(FAKES_ROOT), os.environ.get("PYTHONPATH")])
            ),
        },
    )
    try:
        if slave is not None:
            os.close(slave)
        assert proc.stdout.readline().strip() == "moving"
        if how == "terminal closed":
            os.close(master)
            master = None
        else:
            proc.send_signal(getattr(signal, how))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        if master is not None:
            os.close(master)
    assert proc.returncode == (143 if how == "SIGTERM" else 129), err  # 128 + the signal
    fakes = json.loads((out / "fakes.json").read_text())
    names = [c[0] for c in fakes["calls"]]
    last_servo = max(i for i, n in enumerate(names) if n == "set_servo_angle_j")
    assert ["set_state", [4]] in fakes["calls"][last_servo:]
    assert names.count("set_servo_angle_j") < 1001 and fakes["state"] == 4
    assert fakes["torque"] == [1] * 16  # the hand holds
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "aborted"
    if how == "terminal closed":  # SIGHUP from the kernel, or the hang-up seen first
        assert "SIGHUP" in summary["reason"] or "terminal lost" in summary["reason"]
    else:
        assert summary["stop"]["signal"] == how
