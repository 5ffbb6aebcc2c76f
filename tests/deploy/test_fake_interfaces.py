"""The SDK fakes cannot drift from the real SDKs: fakes, drivers and installed SDKs against one
spec (`tests/fakes/sdk_interfaces.py`, read from the SDKs' source at a pinned commit).

(a) every method a fake defines that the SDK class has has the spec's signature, exactly (names,
    order, defaults, kinds: a fake takes **kwargs only where the real one does), and returns
    what the spec says;
(b) every SDK member the real drivers (`deploy/xarm.py`, `deploy/leap.py`) use, found with
    `ast`, is in the spec and on the fake, and every direct call binds to the spec's signature;
(c) where the SDKs import: the spec against the installed SDKs, and the fakes against them too.
Constructors are exempt from (a): the drivers take the SDK objects as arguments and never build
a fake, so a fake's `__init__` is its own set-up surface (the real constructors the drivers call
are checked in (b) and (c)).
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import inspect
import textwrap
from pathlib import Path

import pytest

from fakes import fake_xarm
from fakes import sdk_interfaces as sdk
from videodex.deploy import leap, xarm

ROOT = Path(__file__).resolve().parents[2]

# the SDK object each receiver expression in a driver holds (xarm.py: both XArm and XArmGripper
# take the XArmAPI as `api`; leap.py: checked against its assignments below)
RECEIVERS: dict[str, dict[str, sdk.SdkApi]] = {
    "xarm": {
        "self.api": sdk.XARM_API,
        "getattr(x_code, cls_name)(code, status=0)": sdk.XARM_CONTROLLER_ERROR,
    },
    "leap": {
        "dxl": sdk.DYNAMIXEL_MODULE,
        "self._dxl": sdk.DYNAMIXEL_MODULE,
        "self.port": sdk.PORT_HANDLER,
        "self.ph": sdk.PACKET_HANDLER,
        "self._writer": sdk.GROUP_SYNC_WRITE,
        "w": sdk.GROUP_SYNC_WRITE,
        "self._reader": sdk.GROUP_SYNC_READ,
        "self._hw_reader": sdk.GROUP_SYNC_READ,
    },
}
# callables the drivers reach without a receiver -> the SDK objects they make
CALLABLES: dict[str, dict[str, tuple[sdk.SdkApi, ...]]] = {
    "xarm": {
        "XArmAPI": (sdk.XARM_API,),
        "getattr(x_code, cls_name)": (sdk.XARM_CONTROLLER_ERROR, sdk.XARM_CONTROLLER_WARN),
    },
    "leap": {},
}
# what the module-level factories and classes of dynamixel_sdk make
MAKES = {
    "PacketHandler": sdk.PACKET_HANDLER,
    "PortHandler": sdk.PORT_HANDLER,
    "GroupSyncRead": sdk.GROUP_SYNC_READ,
    "GroupSyncWrite": sdk.GROUP_SYNC_WRITE,
}
SDK_MODULES = {**sdk.XARM_MODULES, **sdk.DYNAMIXEL_MODULES}
DRIVERS = {"xarm": xarm, "leap": leap}

# public members of the fakes that are test controls, not SDK members
FAKE_ONLY = {"FakeXArmAPI": {"inject_feedback", "inject_error", "names"}}


def _fd():
    """fake_dynamixel subclasses the real PortHandler: without dynamixel-sdk it cannot exist."""
    pytest.importorskip(
        "dynamixel_sdk", reason="dynamixel-sdk is not installed (its fake needs it)"
    )
    from fakes import fake_dynamixel

    return fake_dynamixel


def _fake(api: sdk.SdkApi):
    """(fake class, a fresh instance) standing in for `api`, or None where the fakes run the
    real SDK class (PacketHandler, GroupSync*, the module)."""
    if api is sdk.XARM_API:
        return fake_xarm.FakeXArmAPI, fake_xarm.FakeXArmAPI()
    if api is sdk.PORT_HANDLER:
        fd = _fd()
        return fd.FakePortHandler, fd.FakePortHandler(fd.FakeBus())
    if api is sdk.SERIAL:
        fd = _fd()
        return fd.FakeSerial, fd.FakeSerial(fd.FakeBus())
    return None


FAKED = [sdk.XARM_API, sdk.PORT_HANDLER, sdk.SERIAL]


def _importable(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


HAVE_DXL = _importable("dynamixel_sdk")


def _own_members(cls: type) -> dict[str, object]:
    """The methods and properties `cls` defines itself (not inherited)."""
    return {k: v for k, v in vars(cls).items() if inspect.isfunction(v) or isinstance(v, property)}


def _shape_ok(value, returns: str) -> bool:
    """Does `value` follow the return convention ('None', 'code', '(code, value)', ...)?"""
    if returns == "None":
        return value is None
    if returns == "code":
        return isinstance(value, int) and not isinstance(value, bool)
    n = len(ast.parse(returns, mode="eval").body.elts)
    return isinstance(value, tuple | list) and len(value) == n and isinstance(value[0], int)


# ---------------------------------------------------------------------------------------- (a)
@pytest.mark.parametrize("api", FAKED, ids=lambda a: a.name)
def test_fake_signatures_are_the_specs(api):
    cls, instance = _fake(api)
    own = _own_members(cls)
    unknown = {m for m in own if not m.startswith("_")}
    unknown -= set(api.methods) | api.attributes | FAKE_ONLY.get(cls.__name__, set())
    assert not unknown, (
        f"{cls.__name__} defines {sorted(unknown)}, which {api.name} lacks in the spec: add the "
        f"real signature to sdk_interfaces.py, or list it in FAKE_ONLY if it is a test control"
    )
    wrong = [
        f"{m}{sdk.signature_text(f)} != spec {m}{api.methods[m].signature}"
        for m, f in own.items()
        if m in api.methods
        and m != "__init__"
        and sdk.signature_text(f) != api.methods[m].signature
    ]
    wrong += [
        f"{m}: an attribute of the SDK, a method of the fake"
        for m in own
        if m in api.attributes and not isinstance(own[m], property)
    ]
    assert not wrong, f"{cls.__name__} drifted from {api.name} ({api.source}):\n" + "\n".join(wrong)
    missing = sorted(m for m in {*api.methods, *api.attributes} if not hasattr(instance, m))
    assert not missing, f"{cls.__name__} lacks {missing}, members of {api.name} in the spec"


# the arguments of one call of each FakeXArmAPI method (on a connected, servo-ready fake)
XARM_ARGS = {
    "set_servo_angle_j": (([0.0] * 6,), {"is_radian": True}),
    "set_servo_cartesian": (([300.0, 0.0, 300.0, 3.14, 0.0, 0.0],), {"is_radian": True}),
    "set_gripper_mode": ((0,), {}),
    "set_gripper_enable": ((True,), {}),
    "set_gripper_speed": ((3000.0,), {}),
    "set_gripper_position": ((400.0,), {}),
}


@pytest.mark.parametrize("method", sorted(set(sdk.XARM_API.methods) - {"__init__"}))
def test_fake_xarm_returns_what_the_sdk_returns(method):
    api = fake_xarm.FakeXArmAPI()
    api.connect()
    api.motion_enable(True)
    api.set_mode(1)
    api.set_state(0)
    api.set_gripper_enable(True)
    args, kwargs = XARM_ARGS.get(method, ((), {}))
    assert hasattr(api, method), f"FakeXArmAPI lacks {method}"
    value = getattr(api, method)(*args, **kwargs)
    returns = sdk.XARM_API.methods[method].returns
    assert _shape_ok(value, returns), f"FakeXArmAPI.{method} returned {value!r}, SDK: {returns}"
    if method == "get_servo_angle":
        assert len(value[1]) == 7, "XArmAPI.get_servo_angle() returns the angles of 7 joints"


# ---------------------------------------------------------------------------------------- (b)
def _parents(tree: ast.AST) -> dict[ast.AST, ast.AST]:
    return {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}


def _bind(sig: inspect.Signature, call: ast.Call, module) -> str | None:
    """None if `call`'s arguments fit `sig` (first parameter `self` dropped), else why not."""
    params = list(sig.parameters.values())
    if params and params[0].name == "self":
        sig = sig.replace(parameters=params[1:])
    args: list[object] = []
    for a in call.args:
        if isinstance(a, ast.Starred):  # *CONSTANT of the driver module
            if not (isinstance(a.value, ast.Name) and hasattr(module, a.value.id)):
                return f"cannot resolve {ast.unparse(a)}: extend _bind"
            args += list(getattr(module, a.value.id))
        else:
            args.append(a)
    if any(k.arg is None for k in call.keywords):
        return f"cannot resolve **kwargs in {ast.unparse(call)}: extend _bind"
    try:
        sig.bind(*args, **{k.arg: k.value for k in call.keywords})
    except TypeError as exc:
        return f"{exc} (signature {sig})"
    return None


def _scan(name: str) -> tuple[set[tuple[str, str]], list[str]]:
    """Driver `name`'s uses of the SDK: ({(SDK class, member)}, the uses that the spec or the
    fake does not cover)."""
    module = DRIVERS[name]
    path = Path(module.__file__)
    tree = ast.parse(path.read_text())
    parent = _parents(tree)
    receivers, callables = RECEIVERS[name], CALLABLES[name]
    out: list[str] = []
    seen: set[tuple[str, str]] = set()

    def where(node: ast.AST) -> str:
        return f"{path.name}:{node.lineno}: {ast.unparse(node)}"

    sdk_names: set[str] = set()  # names bound by an SDK import
    tops = {m.split(".")[0] for m in SDK_MODULES}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in SDK_MODULES:
            for alias in node.names:
                if alias.name not in SDK_MODULES[node.module]:
                    out.append(f"{where(node)}: {alias.name} is not in the spec")
                sdk_names.add(alias.asname or alias.name)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in tops:
            out.append(f"{where(node)}: module {node.module} is not in the spec")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in SDK_MODULES:
                    sdk_names.add(alias.asname or alias.name)
                elif alias.name.split(".")[0] in tops:
                    out.append(f"{where(node)}: module {alias.name} is not in the spec")

    covered: set[ast.AST] = set()
    for node in ast.walk(tree):
        text = ast.unparse(node) if isinstance(node, ast.expr) else None
        if text in receivers or text in callables:
            covered |= set(ast.walk(node))
        # a receiver's member: in the spec, on the fake, and a call that fits the signature
        member = None
        if isinstance(node, ast.Attribute) and ast.unparse(node.value) in receivers:
            member = node.value, node.attr
        elif (  # getattr(receiver, "name", ...) / hasattr(receiver, "name")
            isinstance(node, ast.Call)
            and ast.unparse(node.func) in ("getattr", "hasattr")
            and ast.unparse(node.args[0]) in receivers
            and isinstance(node.args[1], ast.Constant)
        ):
            member = node.args[0], node.args[1].value
        if member is not None:
            api, m = receivers[ast.unparse(member[0])], member[1]
            seen.add((api.name, m))
            if m not in api.methods and m not in api.attributes:
                out.append(f"{where(node)}: {api.name} has no {m} in the spec")
                continue
            # (without dynamixel-sdk its fake cannot exist: the spec is checked alone)
            fake = _fake(api) if api in FAKED and (api is sdk.XARM_API or HAVE_DXL) else None
            if fake is not None and not hasattr(fake[1], m):
                out.append(f"{where(node)}: the fake {fake[0].__name__} has no {m}")
            call = parent.get(node)
            if isinstance(call, ast.Call) and call.func is node:
                sigs = [api.signature(m)] if m in api.methods else []
                if m in MAKES and api is sdk.DYNAMIXEL_MODULE and m not in api.methods:
                    sigs.append(MAKES[m].signature("__init__"))
                if fake is not None and m in api.methods and hasattr(fake[0], m):
                    sigs.append(inspect.signature(getattr(fake[0], m)))
                for sig in sigs:
                    if why := _bind(sig, call, module):
                        out.append(f"{where(call)}: {why}")
        if isinstance(node, ast.Call) and ast.unparse(node.func) in callables:
            for api in callables[ast.unparse(node.func)]:
                if why := _bind(api.signature("__init__"), node, module):
                    out.append(f"{where(node)}: {api.name}: {why}")
        # what a receiver holds: an SDK object assigned to an unknown target is unchecked
        if isinstance(node, ast.Assign):
            made = {
                MAKES[c.func.attr].name
                for c in ast.walk(node.value)
                if isinstance(c, ast.Call)
                and isinstance(c.func, ast.Attribute)
                and ast.unparse(c.func.value) in receivers
                and c.func.attr in MAKES
            }
            if isinstance(node.value, ast.Name) and node.value.id in sdk_names:
                made = {receivers[node.value.id].name}
                covered.add(node.value)
            for target in node.targets:
                held = receivers.get(ast.unparse(target))
                if made and (held is None or {held.name} != made):
                    out.append(f"{where(node)}: holds {made}; add the target to RECEIVERS")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in sdk_names and node not in covered:
            out.append(f"{where(node)}: an SDK use this test does not see; add it to RECEIVERS")
    return seen, out


@pytest.mark.parametrize("name", sorted(DRIVERS))
def test_every_sdk_use_of_the_drivers_is_in_the_spec_and_the_fake(name):
    _, problems = _scan(name)
    assert not problems, "\n".join(problems)


def test_the_scan_sees_what_the_drivers_use():
    """Guards the scanner: it finds uses the drivers are known to make, `getattr` ones too."""
    seen = _scan("xarm")[0] | _scan("leap")[0]
    x, ph, rd = sdk.XARM_API.name, sdk.PACKET_HANDLER.name, sdk.GROUP_SYNC_READ.name
    for use in [(x, "set_servo_angle_j"), (x, "error_code"), (x, "tcp_offset"), (ph, "ping")]:
        assert use in seen, use
    for use in [(x, "get_err_warn_code"), (ph, "write2ByteTxRx"), (rd, "getData")]:
        assert use in seen, use


def test_spec_versions_are_the_pins():
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if "==" in line and not line.startswith("#"):
            pkg, version = line.split("==", 1)
            pins[pkg.strip().lower().replace("_", "-")] = version.strip()
    for src in (sdk.XARM, sdk.DYNAMIXEL, sdk.PYSERIAL):
        assert pins.get(src.package) == src.version, (
            f"requirements.lock pins {src.package}=={pins.get(src.package)}, the spec was read "
            f"from {src.version} ({src.repo}@{src.commit[:8]}): re-read it (sdk_interfaces.py)"
        )


# ---------------------------------------------------------------------------------------- (c)
def _installed(api: sdk.SdkApi):
    """The installed class / module of `api` (skips with a message when its SDK is absent)."""
    top = api.name.split(".")[0]
    pytest.importorskip(
        top, reason=f"{api.source.package} is not installed: nothing to check against"
    )
    parts = api.name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for p in parts[k:]:
            obj = getattr(obj, p)
        return obj
    raise AssertionError(api.name)


def _self_attributes(cls: type) -> set[str]:
    """Names assigned as `self.X = ...` in the source of `cls` and its bases."""
    out: set[str] = set()
    for c in cls.__mro__:
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(c)))
        except (OSError, TypeError):
            continue  # a C base (io.RawIOBase)
        out |= {
            t.attr
            for n in ast.walk(tree)
            if isinstance(n, ast.Assign | ast.AugAssign | ast.AnnAssign)
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
            if isinstance(t, ast.Attribute) and ast.unparse(t.value) == "self"
        }
    return out


@pytest.mark.parametrize("api", sdk.ALL, ids=lambda a: a.name)
def test_spec_is_the_installed_sdk(api):
    real = _installed(api)
    installed = importlib.metadata.version(api.source.package)
    wrong = [
        f"{m}: installed {m}{sdk.signature_text(getattr(real, m))}, spec {m}{spec.signature}"
        for m, spec in api.methods.items()
        if not hasattr(real, m) or sdk.signature_text(getattr(real, m)) != spec.signature
    ]
    have = set(dir(real)) | (_self_attributes(real) if inspect.isclass(real) else set())
    wrong += [f"{a}: not an attribute of the installed {api.name}" for a in api.attributes - have]
    assert not wrong, (
        f"{api.name}: the spec (read from {api.source.version}) differs from the installed "
        f"{api.source.package} {installed}: re-read it (sdk_interfaces.py):\n" + "\n".join(wrong)
    )


@pytest.mark.parametrize("api", FAKED, ids=lambda a: a.name)
def test_fake_signatures_are_the_installed_sdks(api):
    real = _installed(api)
    cls, _ = _fake(api)
    wrong = [
        f"{m}{sdk.signature_text(f)} != installed {m}{sdk.signature_text(getattr(real, m))}"
        for m, f in _own_members(cls).items()
        if m != "__init__"
        and inspect.isfunction(f)
        and inspect.isfunction(getattr(real, m, None))
        and sdk.signature_text(f) != sdk.signature_text(getattr(real, m))
    ]
    assert not wrong, f"{cls.__name__} drifted from the installed {api.name}:\n" + "\n".join(wrong)


def _self_uses(fn) -> tuple[set[str], set[str]]:
    """(attributes `fn` assigns on self, methods it calls on self.ser)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    assigned = {
        t.attr
        for n in ast.walk(tree)
        if isinstance(n, ast.Assign)
        for t in n.targets
        if isinstance(t, ast.Attribute) and ast.unparse(t.value) == "self"
    }
    on_ser = {
        n.func.attr
        for n in ast.walk(tree)
        if isinstance(n, ast.Call)
        and isinstance(n.func, ast.Attribute)
        and ast.unparse(n.func.value) == "self.ser"
    }
    return assigned, on_ser


def test_fake_serial_has_what_the_installed_port_handler_uses():
    real = _installed(sdk.PORT_HANDLER)
    fd = _fd()
    used = {
        n.attr
        for n in ast.walk(ast.parse(inspect.getsource(real)))
        if isinstance(n, ast.Attribute) and ast.unparse(n.value) == "self.ser"
    }
    spec = set(sdk.SERIAL.methods) | sdk.SERIAL.attributes
    assert used <= spec, f"PortHandler uses self.ser.{sorted(used - spec)}: add to sdk.SERIAL"
    serial = fd.FakeSerial(fd.FakeBus())
    assert all(hasattr(serial, m) for m in used), f"FakeSerial lacks {used - set(dir(serial))}"
    # the fake's setupPort does to the port what the real one does, on a FakeSerial
    fake, sdk_ = _self_uses(fd.FakePortHandler.setupPort), _self_uses(real.setupPort)
    assert fake == sdk_, (
        f"FakePortHandler.setupPort sets self.{sorted(fake[0])} and calls self.ser."
        f"{sorted(fake[1])}; the installed PortHandler.setupPort: {sorted(sdk_[0])}, {sorted(sdk_[1])}"
    )
