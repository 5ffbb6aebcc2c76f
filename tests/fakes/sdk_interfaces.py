"""The SDK interfaces the deploy drivers and their fakes rely on, as read from the SDKs' source.

`fake_xarm.FakeXArmAPI` stands in for `xarm.wrapper.XArmAPI`; `fake_dynamixel.FakePortHandler`
is the real `dynamixel_sdk.PortHandler` with its `serial.Serial` replaced by `FakeSerial`. A fake
whose signatures drift from the SDK's lets a test pass on a call the robot would refuse, so
`tests/deploy/test_fake_interfaces.py` checks, against this spec: the fakes' signatures, every
SDK call the drivers (`xarm.py`, `leap.py`) make, the pins in requirements.lock, and (where the
SDKs import) the installed SDKs themselves.

Where it came from. Signatures are written as `str(inspect.signature(f))` prints them, `self`
included, annotations dropped; `returns` is the return convention of the SDK's docstring or
source ("code": an int, 0 on success; a parenthesised tuple: that many values).
- xarm-python-sdk 1.18.4 (`XARM`): xArm-Developer/xArm-Python-SDK at commit 76c8800c (the one
  that sets `__version__ = '1.18.4'`), xarm/wrapper/xarm_api.py and xarm/core/config/x_code.py;
  the 1.18.4 wheel's files are byte-identical to that commit.
- dynamixel-sdk 4.1.0 (`DYNAMIXEL`): ROBOTIS-GIT/DynamixelSDK at commit bc3232f4 ("Update
  versioning to 4.1.0", branch feature-cpp-raii; main said 4.0.5 then), python/src/dynamixel_sdk;
  the 4.1.0 wheel differs from it by one line in the body of `GroupSyncRead.txRxPacket` (no
  walrus), in no signature.
- pyserial 3.5 (`PYSERIAL`): pyserial/pyserial at tag v3.5, serial/serialposix.py and
  serialutil.py (only the members `PortHandler` uses on its `ser`); byte-identical to the wheel.

Regenerate after changing a pin: the test names each entry whose installed signature differs;
read the new source of those methods (signature, docstring's `:return:`), update the entries and
the `Source` (version, commit), and make the fakes match.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
from collections.abc import Callable, Mapping
from types import MappingProxyType


def parse_signature(text: str) -> inspect.Signature:
    """'(self, a, b=1, **kwargs)' -> the inspect.Signature (defaults must be literals)."""
    fn = ast.parse(f"def _f{text}: ...").body[0]
    assert isinstance(fn, ast.FunctionDef)
    a, kind = fn.args, inspect.Parameter
    positional = [*a.posonlyargs, *a.args]
    defaults = [inspect.Parameter.empty] * (len(positional) - len(a.defaults))
    defaults += [ast.literal_eval(d) for d in a.defaults]
    n_only = len(a.posonlyargs)
    params = [
        kind(p.arg, kind.POSITIONAL_ONLY if i < n_only else kind.POSITIONAL_OR_KEYWORD, default=d)
        for i, (p, d) in enumerate(zip(positional, defaults, strict=True))
    ]
    if a.vararg:
        params.append(kind(a.vararg.arg, kind.VAR_POSITIONAL))
    for p, d in zip(a.kwonlyargs, a.kw_defaults, strict=True):
        default = inspect.Parameter.empty if d is None else ast.literal_eval(d)
        params.append(kind(p.arg, kind.KEYWORD_ONLY, default=default))
    if a.kwarg:
        params.append(kind(a.kwarg.arg, kind.VAR_KEYWORD))
    return inspect.Signature(params)


def signature_text(fn: Callable) -> str:
    """`str(inspect.signature(fn))` without annotations: the form the spec is written in."""
    sig = inspect.signature(fn)
    params = [p.replace(annotation=inspect.Parameter.empty) for p in sig.parameters.values()]
    return str(sig.replace(parameters=params, return_annotation=inspect.Signature.empty))


@dataclasses.dataclass(frozen=True)
class Source:
    """A package as pinned in requirements.lock and the upstream commit its source was read at."""

    package: str
    version: str
    repo: str
    commit: str


@dataclasses.dataclass(frozen=True)
class Method:
    """signature: `str(inspect.signature(...))` without annotations; returns: the convention."""

    signature: str
    returns: str


@dataclasses.dataclass(frozen=True)
class SdkApi:
    """A class (or module: `self`-less functions) of an SDK. name: its import path (a class
    importable from a module, possibly nested: 'xarm.core.config.x_code.ControllerError');
    methods: the members the project calls or its fakes define; attributes: properties,
    instance attributes or module constants the project reads."""

    name: str
    source: Source
    methods: Mapping[str, Method]
    attributes: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", MappingProxyType(dict(self.methods)))
        for spec in self.methods.values():
            parse_signature(spec.signature)  # raises on a typo
        if both := self.attributes & set(self.methods):
            raise ValueError(f"{self.name}: {sorted(both)} listed as methods and attributes")

    def signature(self, method: str) -> inspect.Signature:
        return parse_signature(self.methods[method].signature)


XARM = Source(
    "xarm-python-sdk",
    "1.18.4",
    "xArm-Developer/xArm-Python-SDK",
    "76c8800c77a61b0141d10b108c6644ed8db50876",
)
DYNAMIXEL = Source(
    "dynamixel-sdk", "4.1.0", "ROBOTIS-GIT/DynamixelSDK", "bc3232f4681e622011278c11ce09176c8a240a92"
)
PYSERIAL = Source(
    "pyserial", "3.5", "pyserial/pyserial", "0e7634747568547b8a7f9fd0c48ed74f16af4b23"
)

M = Method
XARM_API = SdkApi(
    "xarm.wrapper.XArmAPI",
    XARM,
    {
        "__init__": M("(self, port=None, is_radian=False, do_not_open=False, **kwargs)", "None"),
        "connect": M("(self, port=None, baudrate=None, timeout=None, axis=None, **kwargs)", "None"),
        "disconnect": M("(self)", "None"),
        "clean_warn": M("(self)", "code"),
        "clean_error": M("(self)", "code"),
        "motion_enable": M("(self, enable=True, servo_id=None)", "code"),
        "set_mode": M("(self, mode=0, detection_param=0)", "code"),
        "set_state": M("(self, state=0)", "code"),
        "get_err_warn_code": M("(self, show=False, lang='en')", "(code, [error_code, warn_code])"),
        "emergency_stop": M("(self)", "None"),
        "set_servo_angle_j": M(
            "(self, angles, speed=None, mvacc=None, mvtime=None, is_radian=None, **kwargs)", "code"
        ),
        "set_servo_cartesian": M(
            "(self, mvpose, speed=None, mvacc=None, mvtime=0, is_radian=None, "
            "is_tool_coord=False, **kwargs)",
            "code",
        ),
        # servo_id None: the angles of joints 1-7 (a 6-axis arm pads the 7th)
        "get_servo_angle": M(
            "(self, servo_id=None, is_radian=None, is_real=False)", "(code, angles)"
        ),
        "set_gripper_mode": M("(self, mode, **kwargs)", "code"),
        "set_gripper_enable": M("(self, enable, **kwargs)", "code"),
        "set_gripper_speed": M("(self, speed, **kwargs)", "code"),
        "set_gripper_position": M(
            "(self, pos, wait=False, speed=None, auto_enable=False, timeout=None, **kwargs)", "code"
        ),
        "get_gripper_position": M("(self, **kwargs)", "(code, pos)"),
    },
    frozenset({"connected", "error_code", "warn_code", "tcp_offset"}),  # properties
)
# `xarm.describe_codes`: x_code.ControllerError(code, status=0).title['en']
XARM_CONTROLLER_ERROR = SdkApi(
    "xarm.core.config.x_code.ControllerError",
    XARM,
    {"__init__": M("(self, code, status=0)", "None")},
    frozenset({"title"}),
)
XARM_CONTROLLER_WARN = dataclasses.replace(
    XARM_CONTROLLER_ERROR, name="xarm.core.config.x_code.ControllerWarn"
)
XARM_MODULES = {"xarm.wrapper": {"XArmAPI"}, "xarm.core.config": {"x_code"}}

DYNAMIXEL_MODULE = SdkApi(
    "dynamixel_sdk",
    DYNAMIXEL,
    # a factory: Protocol2PacketHandler() for protocol_version 2.0
    {"PacketHandler": M("(protocol_version)", "Protocol2PacketHandler")},
    frozenset({"PortHandler", "GroupSyncRead", "GroupSyncWrite", "COMM_SUCCESS"}),
)
PORT_HANDLER = SdkApi(
    "dynamixel_sdk.PortHandler",
    DYNAMIXEL,
    {
        "__init__": M("(self, port_name)", "None"),
        "openPort": M("(self)", "bool"),
        "closePort": M("(self)", "None"),
        "getPortName": M("(self)", "str"),
        "setBaudRate": M("(self, baudrate)", "bool"),
        # opens `ser` (a serial.Serial); the fake's override opens a FakeSerial instead
        "setupPort": M("(self, cflag_baud)", "bool"),
    },
    # what setupPort sets or reads on self (the fake's override must keep them)
    frozenset({"ser", "is_open", "baudrate", "port_name", "tx_time_per_byte"}),
)
PACKET_HANDLER = SdkApi(
    "dynamixel_sdk.protocol2_packet_handler.Protocol2PacketHandler",
    DYNAMIXEL,
    {
        "ping": M("(self, port, dxl_id)", "(model_number, result, error)"),
        "getTxRxResult": M("(self, result)", "str"),
        "getRxPacketError": M("(self, error)", "str"),
        **{
            f"read{n}ByteTxRx": M("(self, port, dxl_id, address)", "(data, result, error)")
            for n in (1, 2, 4)
        },
        **{
            f"write{n}ByteTxRx": M("(self, port, dxl_id, address, data)", "(result, error)")
            for n in (1, 2, 4)
        },
    },
)
GROUP_SYNC_READ = SdkApi(
    "dynamixel_sdk.GroupSyncRead",
    DYNAMIXEL,
    {
        "__init__": M("(self, port, ph, start_address, data_length)", "None"),
        "addParam": M("(self, dxl_id)", "bool"),
        "txRxPacket": M("(self)", "result"),
        "isAvailable": M("(self, dxl_id, address, data_length)", "bool"),
        "getData": M("(self, dxl_id, address, data_length)", "int"),
    },
)
GROUP_SYNC_WRITE = SdkApi(
    "dynamixel_sdk.GroupSyncWrite",
    DYNAMIXEL,
    {
        "__init__": M("(self, port, ph, start_address, data_length)", "None"),
        "addParam": M("(self, dxl_id, data)", "bool"),
        "clearParam": M("(self)", "None"),
        "txPacket": M("(self)", "result"),
    },
)
DYNAMIXEL_MODULES = {"dynamixel_sdk": set(DYNAMIXEL_MODULE.methods) | DYNAMIXEL_MODULE.attributes}

# the members of serial.Serial that dynamixel_sdk's PortHandler uses on `self.ser`
SERIAL = SdkApi(
    "serial.Serial",
    PYSERIAL,
    {
        "read": M("(self, size=1)", "bytes"),
        "write": M("(self, data)", "int"),  # bytes written
        "reset_input_buffer": M("(self)", "None"),
        "close": M("(self)", "None"),
    },
    frozenset({"in_waiting", "is_open"}),  # a property; an instance attribute
)
del M

ALL = (
    XARM_API,
    XARM_CONTROLLER_ERROR,
    XARM_CONTROLLER_WARN,
    DYNAMIXEL_MODULE,
    PORT_HANDLER,
    PACKET_HANDLER,
    GROUP_SYNC_READ,
    GROUP_SYNC_WRITE,
    SERIAL,
)
BY_NAME = {api.name: api for api in ALL}
