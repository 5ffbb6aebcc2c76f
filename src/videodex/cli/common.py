"""Shared pieces of the command line: the one error handler, renamed flags, choices, output.

Error contract (every command): bad input prints one line `error: <input>: <reason>` on stderr
and exits 2, a run that produced nothing exits 1, never a traceback; `videodex --debug CMD`
shows the traceback. Commands refuse their own arguments with `fail` and let a stage's
`videodex.errors.VideodexError` (or an OSError) rise: `Group.main`, the one handler of every
app made by `app()`, prints it. Click's usage errors (a bad choice, a negative count) come out
the same way.
"""

from __future__ import annotations

import ast
import enum
import functools
import json
import re
import sys
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
import typer.core

# typer vendors click: its exception types live in typer._click (typer exports BadParameter only)
from typer._click import exceptions as click_exc

import videodex
from videodex.errors import is_input_error

ALLOW_MIXED = "--allow-mixed-sources"


def fail(msg: str) -> NoReturn:
    """Refuse a command-line value: `msg` names the input and the reason ("--n -5: ...").
    Prints the one line itself (so it works in any Typer app, tests' too) and exits 2."""
    _error(one_line(msg))
    raise typer.Exit(2)


# ------------------------------------------------------------------------ the one handler
class _State:
    debug = False  # set by the app's --debug; reset at the start of every invocation


STATE = _State()

# Old spellings kept for one release (hidden: not in --help); a use warns and maps onto the new
# flag. Keyed by the command's name (unique across the app).
RENAMED: dict[str, dict[str, str]] = {
    "retarget": {"--robot": "--embodiment", "--scale": "--metric-scale"},
    "retarget-hand": {"--robot": "--embodiment"},
    "teleop": {"--robot": "--embodiment", "--scale": "--wrist-scale"},
    "collect": {"--objects": "--split"},
    "experiment": {"--quick": "--smoke", "--no-quick": "--no-smoke"},
    "demo": {"--quick": "--smoke", "--no-quick": "--no-smoke"},
}


def rename_flags(group: typer.core.TyperGroup, args: list[str]) -> list[str]:
    """`args` with the deprecated flags of the command they call replaced (and a warning)."""
    cmd: Any = group
    name, i = "", 0
    while i < len(args) and isinstance(cmd, typer.core.TyperGroup):
        if args[i].startswith("-"):  # the groups' own options are flags without values
            i += 1
            continue
        cmd, name = cmd.commands.get(args[i]), args[i]
        i += 1
        if cmd is None:
            return args
    table = RENAMED.get(name, {})
    out = list(args[:i])
    for j, a in enumerate(args[i:], start=i):
        if a == "--":
            return out + args[j:]
        flag, eq, value = a.partition("=")
        if flag in table:
            new = table[flag]
            typer.secho(
                f"warning: `{name} {flag}` is deprecated, use {new} (the old name goes in the "
                "next release)",
                fg=typer.colors.YELLOW,
                err=True,
            )
            a = new + eq + value
        out.append(a)
    return out


def one_line(msg: str) -> str:
    """A message on one line, its leading "<input>: " once ("a.pt: a.pt: x" -> "a.pt: x")."""
    msg = "; ".join(s.strip() for s in str(msg).splitlines() if s.strip()) or "(no message)"
    while (m := re.match(r"(.+?): \1: ", msg)) is not None:
        msg = msg[len(m.group(1)) + 2 :]
    return msg


def _usage_line(e: click_exc.UsageError) -> str:
    msg = e.format_message()
    if m := re.match(r"Invalid value for '([^']+)': (?:Value error, )?(.*)", msg, re.S):
        flag, reason = m.groups()
        v = re.match(r"('.*?') is (not one of .*)", reason, re.S)  # "--backend 'ur5': not one of"
        msg = f"{flag} {v.group(1)}: {v.group(2)}" if v else f"{flag}: {reason}"
    hint = f" (see `{e.ctx.command_path} --help`)" if e.ctx is not None else ""
    return one_line(msg) + hint


def _os_line(e: OSError) -> str:
    """ "<path>: <reason>" of an OSError: the path it failed on (an output folder, say)."""
    if e.filename is None:
        return one_line(str(e))
    where = str(e.filename) + (f" -> {e.filename2}" if e.filename2 is not None else "")
    return f"{where}: {e.strerror or type(e).__name__}"


def _error(msg: str) -> None:
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)


class Group(typer.core.TyperGroup):
    """The app's groups: every command runs under one error handler (module docstring)."""

    def main(  # type: ignore[override]
        self,
        args: list[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        STATE.debug = False
        args = rename_flags(self, list(sys.argv[1:] if args is None else args))
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
            code = rv if isinstance(rv, int) else 0  # an Exit comes back as its code
        except click_exc.NoArgsIsHelpError as e:
            if not typer.core.HAS_RICH:  # rich printed the help already
                e.show()
            code = e.exit_code
        except click_exc.UsageError as e:
            _error(_usage_line(e))
            code = e.exit_code
        except click_exc.ClickException as e:
            _error(one_line(e.format_message()))
            code = e.exit_code
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            code = 1
        except Exception as e:
            if STATE.debug:
                raise
            if is_input_error(e):
                _error(one_line(str(e)))
                code = getattr(e, "exit_code", 2)
            elif isinstance(e, OSError):
                _error(_os_line(e))
                code = 2
            else:
                _error(
                    f"internal error {type(e).__name__}: {one_line(str(e))} (`videodex --debug "
                    "...` shows the traceback; please report it)"
                )
                code = 1
        if standalone_mode:
            sys.exit(code)
        return code


def app(**kwargs: Any) -> typer.Typer:
    """A Typer app (or sub-app) under the one handler."""
    return typer.Typer(cls=Group, pretty_exceptions_show_locals=False, **kwargs)


# ----------------------------------------------------------------------------- choices
class _Mirror(enum.StrEnum):
    """A copy of a library enum's members (`choice`); pickles as its plain value, so a member
    sent to a worker process arrives as the string the library turns into its own enum."""

    def __reduce_ex__(self, protocol: Any) -> tuple[type[str], tuple[str]]:
        return str, (self.value,)


@functools.cache
def choice(module: str, name: str) -> type[enum.StrEnum]:
    """The StrEnum `module.name` as an option type, read from its source without importing the
    module: `videodex --help` must not import torch or scipy (seconds) for a list of names. The
    command gets a member of this mirror, equal to the value of the real enum's member (a test
    checks the two agree); the library converts it (`GravityMethod(x)`)."""
    path = Path(videodex.__file__).parent.joinpath(*module.split(".")[1:]).with_suffix(".py")
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ClassDef) and node.name == name:
            members = {
                s.targets[0].id: s.value.value
                for s in node.body
                if isinstance(s, ast.Assign)
                and isinstance(s.targets[0], ast.Name)
                and isinstance(s.value, ast.Constant)
            }
            mirror = _Mirror(name, members)
            mirror.source = f"{module}:{name}"  # type: ignore[attr-defined]  # for the test
            return mirror  # type: ignore[return-value]
    raise LookupError(f"{module}: no enum {name}")


def with_extra(name: str, base: type[enum.StrEnum], **extra: str) -> type[enum.StrEnum]:
    """A choice of `base`'s values plus a few of the CLI's own (e.g. hand: right | left | any)."""
    return _Mirror(name, {**{m.name: m.value for m in base}, **extra})  # type: ignore[return-value]


# ------------------------------------------------------------------ parallel work (engine)
# `--engine` and `--workers` of every command that runs work in parallel (retarget, sim
# collect, sim eval, synth, experiment): one definition, one meaning (`videodex.engine`).
Engine = choice("videodex.engine", "Engine")
EngineOpt = Annotated[
    Engine,
    typer.Option(
        help="where the work runs: local (processes on this machine) | ray (Ray tasks on the "
        "cluster at RAY_ADDRESS, else on a local Ray instance)"
    ),
]
WORKERS_HELP = (
    "processes on this machine (1: this process); with --engine ray, the Ray tasks at once"
)


def workers_option(default: str | None = None) -> Any:
    """The --workers option (`WorkersOpt`); `default` names what an unset value means
    ("all cores"), for a command whose default is None."""
    return typer.Option(min=1, help=WORKERS_HELP, show_default=default or True)


WorkersOpt = Annotated[int, workers_option()]


# ------------------------------------------------------ where networks run (device, precision)
# `--device` and `--precision` of the commands that train or run a policy (train, predict,
# experiment): one definition, one meaning (`videodex.policy.device`, the one resolver).
def _device_value(value: str) -> str:
    from videodex.policy.device import parse_device

    try:
        return parse_device(value).value
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None


DeviceOpt = Annotated[
    str,
    typer.Option(
        metavar="[auto|cpu|cuda|cuda:N]",
        callback=_device_value,
        help="where the networks run: auto (the GPU when torch sees one, else cpu) | cpu | "
        "cuda | cuda:N; a GPU this machine lacks is refused before any work",
    ),
]
Precision = choice("videodex.policy.device", "Precision")
PrecisionOpt = Annotated[
    Precision,
    typer.Option(
        help="the networks' arithmetic: auto (bf16 on a GPU that has it and on a CPU with "
        "avx512_bf16 / amx_bf16, else fp32) | fp32 | bf16 (autocast of the encoder)"
    ),
]


def resolve_compute(device: str, precision: str) -> Any:
    """The resolved `videodex.policy.device.Compute` of --device / --precision, printed once on
    stderr (stdout stays for results and --json); a device or precision this machine lacks is
    refused in one line (`fail`)."""
    from videodex.policy.device import DeviceError, resolve

    try:
        compute = resolve(device, str(precision))
    except DeviceError as e:
        fail(f"--{e.what} {e.value}: {e.reason}")
    typer.echo(f"compute: {compute}", err=True)
    return compute


# ------------------------------------------------------------------------------ output
def emit_json(obj: Any) -> None:
    """One JSON object on stdout (--json): nothing else goes to stdout."""
    print(json.dumps(obj, default=str))


def results_at(path: Path | str, what: str = "results") -> None:
    """The last line of a command that wrote something: where it is."""
    typer.echo(f"{what}: {path}")


def out_folder(path: Path, flag: str = "--out") -> Path:
    """An output folder (made or resumed): refuse an existing file there."""
    if path.exists() and not path.is_dir():
        fail(f"{flag} {path}: is a file, expected a folder (made, or resumed when it exists)")
    return path


def out_file(path: Path, flag: str = "--out") -> Path:
    """An output file: refuse a folder there or a parent that is a file."""
    if path.is_dir():
        fail(f"{flag} {path}: is a folder, expected a file name")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                fail(f"{flag} {path}: {parent} is a file, not a folder")
            break
    return path


def check_sources(dataset: Path, want: str, allow: bool, what: str) -> None:
    """Refuse to add `want`-source episodes to (or train `what` on) a dataset holding another
    source, unless --allow-mixed-sources. A missing dataset passes."""
    from videodex.data.store import TrajectoryStore

    if allow or not (dataset / "dataset.json").is_file():
        return
    have = sorted(set(TrajectoryStore(dataset).column("source")) - {want, "generated"})
    if have:
        fail(
            f"{dataset}: holds {'/'.join(have)} episodes; {what} {want} episodes mixes sources "
            f"(pass {ALLOW_MIXED} if that is meant)"
        )
