"""Command-line options generated from the config dataclasses (tyro; docs/design.md, "The CLI").

A :class:`Command` names a config dataclass; every field of it, and of the dataclasses nested in
it, becomes an option named after the field (``budget_m`` → ``--budget-m``; nested fields
without their prefix: ``vehicle.drift.current_mps`` → ``--current-mps``), its help text the
field's comment or docstring, its default the field's. :class:`Opt` entries rename a field (to
keep an established spelling), parse it as another type (``--methods bcd,bb``) or leave it out
(:data:`EXCLUDED` lists what every command leaves out, and why). Bad input — a value that does
not parse, an unknown option, a config's own ``__post_init__`` check — is one
:class:`~uivnav.errors.UivnavError` line, which ``uivnav`` prints with exit status 2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import shlex
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from uivnav.errors import UivnavError

_UNSET: Any = object()

# fields no command offers: set by the command itself, or fixed by what a trained model recorded
EXCLUDED = {
    "command": "the command line, recorded by ``uivnav`` itself (shlex.join of its arguments)",
    "actions": "the action-class table: fixed by the shipped policy's checkpoint",
}


@dataclass(frozen=True)
class Opt:
    """How one config field becomes an option, where the default (its name, type) won't do."""

    name: str | None = None  # the option's name without "--" (default: the field's, dashed)
    aliases: tuple[str, ...] = ()  # further spellings, with their dashes
    type: Any = None  # parse as this type instead of the field's …
    default: Any = _UNSET  # … with this default (in that type)
    convert: Callable[[Any], Any] | None = None  # … and turn the parsed value into the field's
    help: str | None = None  # instead of the field's comment or docstring
    metavar: str | None = None
    positional: bool = False
    exclude: bool = False  # not an option: the field keeps its default


EXCLUDE = Opt(exclude=True)
Overrides = dict[type, dict[str, Opt]]


@dataclass(frozen=True)
class Command:
    """One ``uivnav`` sub-command: its options are the fields of ``config()``."""

    name: str  # "benchmark", or "bench render" for a nested one
    help: str  # one line, for ``uivnav --help``
    config: Callable[[], type]  # imports and returns the config dataclass
    run: Callable[[Any], int | None]  # takes the parsed config
    description: str = ""
    options: Callable[[], Overrides] = dict  # imports and returns the per-class overrides
    fixed: dict[str, Any] = field(default_factory=dict)  # config fields the command sets itself
    record: str | None = None  # config field that gets the command line (shlex.join)
    rest: str | None = None  # config field that gets the tokens after "--", as a tuple
    # other configs, chosen by a flag: "dataset --blender" is run for `uivnav dataset --blender`
    variants: tuple[Command, ...] = ()
    drop: str | None = None  # a variant's flag that is no option of its config ("--blender")


def write_json(path: str, obj) -> None:
    """Write a command's JSON result atomically, creating its folder; errors are one line."""
    import json

    from uivnav.files import write_text

    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_text(out, json.dumps(obj, indent=2, default=str) + "\n")
    except OSError as exc:
        raise UivnavError(f"cannot write {str(out)!r} ({exc.strerror})") from None


# --- parsed types ------------------------------------------------------------------------------


def csv(item: type = str, metavar: str = "A,B,...", optional: bool = False):
    """A comma-separated list option (``--methods bcd,bb``) parsed into a tuple of ``item``
    (``optional``: or None, its default)."""
    from tyro.constructors import PrimitiveConstructorSpec

    def parse(args: list[str]) -> tuple | None:
        if optional and args[0] == "None":
            return None
        try:
            return tuple(item(v.strip()) for v in args[0].split(",") if v.strip())
        except ValueError:
            raise ValueError(f"{metavar} must be {item.__name__}s, got {args[0]!r}") from None

    spec = PrimitiveConstructorSpec(
        nargs=1,
        metavar=metavar,
        instance_from_str=parse,
        is_instance=lambda v: isinstance(v, tuple) or (optional and v is None),
        str_from_instance=lambda v: ["None" if v is None else ",".join(str(x) for x in v)],
    )
    return Annotated[Any if optional else tuple, spec]


def csv_or_none(item: type = str, metavar: str = "A,B,..."):
    """:func:`csv`, or None (its default) when the option is not given."""
    return csv(item, metavar, optional=True)


@dataclass(frozen=True)
class RayArgs:
    """``--ray [ADDRESS] --ray-cpus N``, the :class:`~uivnav.parallel.tasks.RayConfig` of a
    field ``ray: RayConfig | None``."""

    # run the tasks on Ray: alone, a Ray started here; 'auto', HOST:PORT or ray://HOST:PORT
    # joins a cluster (the ray extra; docs/scale-out.md)
    ray: str | None = None
    ray_cpus: int | None = None  # CPUs of a local Ray (default: all)


def ray_config(args: RayArgs):
    """The RayConfig of ``--ray`` / ``--ray-cpus`` (None without ``--ray``)."""
    if args.ray is None:
        if args.ray_cpus is not None:
            raise UivnavError("--ray-cpus needs --ray")
        return None
    from uivnav.parallel.tasks import RayConfig

    return RayConfig(args.ray, args.ray_cpus)


RAY = Opt(type=RayArgs, default=RayArgs(), convert=ray_config)
BARE = {"--ray": "local"}  # an option that may stand alone, and the value it then means


# --- from dataclass to tyro --------------------------------------------------------------------


def _default_opt(name: str, ftype: Any) -> Opt:
    """The override every command applies: excluded fields, and Ray as ``--ray``."""
    if name in EXCLUDED:
        return EXCLUDE
    if name == "ray" and any(getattr(a, "__name__", "") == "RayConfig" for a in _args(ftype)):
        return RAY
    return Opt()


def _args(t: Any) -> tuple:
    return typing.get_args(t) or (t,)


def _fields(info, overrides: Overrides, fixed: dict) -> tuple[Any, list[tuple[Any, Opt]]]:
    """tyro's field specs of a dataclass, with our overrides applied: (spec, [(field, opt)])."""
    import tyro
    from tyro.constructors._struct_spec_dataclass import dataclass_rule

    spec = dataclass_rule(info)
    if spec is None:
        return None, []
    mine = overrides.get(info.type, {})
    out = []
    for f in spec.fields:
        if f.name in fixed:
            continue
        opt = mine.get(f.name) or _default_opt(f.name, f.type)
        if opt.exclude:
            continue
        markers: list[Any] = []
        if opt.name or opt.aliases or opt.metavar:
            markers.append(
                tyro.conf.arg(name=opt.name, aliases=opt.aliases or None, metavar=opt.metavar)
            )
        if opt.positional:
            markers.append(tyro.conf.Positional)
        ftype = opt.type if opt.type is not None else f.type
        changes: dict[str, Any] = {"type": Annotated[(ftype, *markers)] if markers else ftype}
        if opt.default is not _UNSET:
            changes["default"] = opt.default
        if opt.help:  # instead of the field's comment or docstring
            changes["helptext"] = opt.help
        out.append((dataclasses.replace(f, **changes), opt))
    return spec, out


def _registry(top: type, overrides: Overrides, fixed: dict):
    from tyro.constructors import ConstructorRegistry, StructConstructorSpec

    registry = ConstructorRegistry()

    @registry.struct_rule
    def rule(info):
        if not dataclasses.is_dataclass(info.type) or info.type is RayArgs:
            return None
        mine = fixed if info.type is top else {}
        spec, fields = _fields(info, overrides, mine)
        if spec is None:
            return None
        convert = {f.name: opt.convert for f, opt in fields if opt.convert}

        def make(**kwargs):
            kwargs = {k: convert[k](v) if k in convert else v for k, v in kwargs.items()}
            return spec.instantiate(**kwargs, **mine)

        return StructConstructorSpec(instantiate=make, fields=tuple(f for f, _ in fields))

    return registry


def _one_line(event) -> str:
    """tyro's parse-error event as one line."""
    from tyro import _errors as e

    def flag(argument) -> str:
        names = [n for n in getattr(argument.lowered, "name_or_flags", None) or () if n[:1] == "-"]
        return "/".join(names) or str(getattr(argument.lowered, "metavar", "") or "argument")

    if isinstance(event, e.BadValue):
        value = f" {event.offending_value!r}" if event.offending_value is not None else ""
        return f"{flag(event.argument)}{value}: {event.reason}"
    if isinstance(event, e.InvalidChoice):
        return (
            f"{flag(event.argument)}: {event.value!r} is not one of "
            f"{', '.join(map(str, event.choices))}"
        )
    if isinstance(event, e.InstantiationFailure):
        head = f"{flag(event.argument)}: " if event.argument is not None else ""
        return head + str(event.message)
    if isinstance(event, e.MissingArgs):
        names = [flag(a.arg) for a in event.missing_arguments]
        extra = getattr(event, "unrecognized_tokens", None)
        tail = f"; unrecognized: {shlex.join(extra)}" if extra else ""
        return f"missing {', '.join(names)}{tail}"
    if isinstance(event, e.UnrecognizedArgs):
        return f"unrecognized argument(s): {shlex.join(event.tokens)}"
    if isinstance(event, e.MutexConflict):
        return f"{event.first_token} and {event.second_token} cannot be given together"
    return f"cannot parse the arguments ({type(event).__name__})"


class ParseError(UivnavError):
    """The command line does not parse (one line, for ``error: …``)."""


def _bare(argv: list[str]) -> list[str]:
    """``--ray`` followed by nothing or by another option becomes ``--ray local``."""
    out = []
    for i, token in enumerate(argv):
        out.append(token)
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if token in BARE and (nxt is None or nxt.startswith("-")):
            out.append(BARE[token])
    return out


def parse(command: Command, argv: list[str], line: list[str] | None = None):
    """The config of ``uivnav COMMAND ARGV``; ``--help`` prints and raises SystemExit(0).
    ``line``: the whole command line to record (default ``uivnav COMMAND ARGV``)."""
    import tyro
    from tyro import _errors

    cls = command.config()
    fixed = dict(command.fixed)
    if command.rest is not None:
        cut = argv.index("--") if "--" in argv else len(argv)
        argv, fixed[command.rest] = argv[:cut], tuple(argv[cut + 1 :])
    if command.record is not None:
        fixed[command.record] = shlex.join(line or ["uivnav", *command.name.split(), *argv])
    argv = _bare(argv)

    def fail(event) -> None:
        text = " ".join(_one_line(event).split())
        raise ParseError(f"{text} (see `uivnav {command.name} --help`)")

    with _errors.on_parse_error(fail):
        return tyro.cli(
            cls,
            args=argv,
            prog=f"uivnav {command.name}",
            description=command.description or command.help,
            registry=_registry(cls, command.options(), fixed),
            config=(tyro.conf.OmitArgPrefixes,),
        )


def help_text(command: Command, width: int = 100) -> str:
    """What ``uivnav COMMAND --help`` prints."""
    out = io.StringIO()
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            parse(command, ["--help"])
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return out.getvalue()


@dataclass(frozen=True)
class Option:
    """One generated option, for the docs and the tests."""

    flags: tuple[str, ...]  # "--budget-m", or ("--sonar", "--no-sonar"); () for a positional
    metavar: str
    default: Any
    help: str
    field: str  # the config field's path, e.g. "vehicle.drift.current_mps"


def options(command: Command) -> Iterator[Option]:
    """Every option of ``command``, walking its config's fields as the parser does."""
    from tyro.constructors import MISSING, MISSING_NONPROP, StructTypeInfo

    overrides = command.options()
    fixed = dict(command.fixed)
    for name in (command.record, command.rest):
        if name is not None:
            fixed[name] = None

    def walk(cls, default, prefix: str, mine: dict) -> Iterator[Option]:
        info = StructTypeInfo.make(cls, default, False)
        _, fields = _fields(info, overrides, mine)
        for f, opt in fields:
            ftype, _ = _strip(f.type)
            value = f.default
            if dataclasses.is_dataclass(ftype):
                yield from walk(ftype, value, f"{prefix}{f.name}.", {})
                continue
            helptext = f.helptext() if callable(f.helptext) else f.helptext
            flag = "--" + (opt.name or f.name).replace("_", "-")
            missing = value is MISSING or value is MISSING_NONPROP
            shown = [m for m in _strip(f.type)[1] if getattr(m, "str_from_instance", None)]
            if shown and not missing and value is not None:
                value = " ".join(shown[0].str_from_instance(value))  # as typed: 40,30
            if opt.positional:
                flags: tuple[str, ...] = ()
            elif ftype is bool:
                flags = (flag, "--no-" + flag[2:])
            else:
                flags = (flag, *opt.aliases)
            yield Option(
                flags=flags,
                metavar=opt.metavar or _metavar(f.type, (opt.name or f.name).upper()),
                default="(required)" if missing else value,
                help=" ".join((helptext or "").split()),
                field=prefix + f.name,
            )

    yield from walk(command.config(), MISSING_NONPROP, "", fixed)


def _metavar(t: Any, fallback: str) -> str:
    """How ``--help`` shows an option's value: INT, FLOAT, STR, W,H, INT INT …"""
    t, meta = _strip(t)
    for m in meta:
        if getattr(m, "metavar", None):
            return m.metavar
    args = [a for a in typing.get_args(t) if a is not type(None)]
    if typing.get_origin(t) in (typing.Union, types.UnionType) and len(args) == 1:
        return _metavar(args[0], fallback)
    if typing.get_origin(t) is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _metavar(args[0], fallback)
            return f"{item} [{item} ...]"
        return " ".join(_metavar(a, fallback) for a in args)
    if typing.get_origin(t) is typing.Literal:
        return "{" + ",".join(map(str, typing.get_args(t))) + "}"
    names = {int: "INT", float: "FLOAT", str: "STR", Path: "PATH", bool: ""}
    return names.get(t, fallback)


def _strip(t: Any) -> tuple[Any, tuple]:
    if typing.get_origin(t) is Annotated:
        return t.__origin__, t.__metadata__
    return t, ()
