"""The generated ``uivnav`` command: help everywhere, one-line errors, options that follow the
config dataclasses, and the command line recorded as ``shlex.join`` of the arguments."""

import dataclasses
import re
import shlex
import subprocess
import sys
import typing

import pytest

from uivnav.cli import main
from uivnav.cli.main import COMMANDS, GROUPS, every_command, find
from uivnav.cli.options import EXCLUDED, help_text, options, parse
from uivnav.errors import UivnavError

ALL = every_command()
NAMES = [c.name for c in ALL]

# every command, sub-command and option that tests, scripts and docs used before the CLI was
# generated (each still parses)
ESTABLISHED = {
    "scenarios": "--show --export",
    "render": "--scenario --world --out --frames --step --water --seed --width --height --start "
    "--no-noise",
    "benchmark": "--scenario --world --generated --tanks --water --sonar --methods --seeds "
    "--budget-m --current-mps --speed-error --heading-noise-deg --out --workers --ray --ray-cpus "
    "--models-dir",
    "dataset": "--sites --tanks --frames --out --ooi --seed --width --height --site-size --ray "
    "--ray-cpus",
    "dataset --blender": "--scenes --samples --frames --out --seed --width --height",
    "dataset --from-video": "--from-video --every --max-frames --resize --out --width --height "
    "--ooi",
    "dataset --from-images": "--from-images --masks --max-frames --resize --out --ooi",
    "train-depth": "--data --out --preset --widths --stem-stride --epochs --batch-size --lr "
    "--lr-decay --val-fraction --ooi --max-frames --seed --bf16 --device --threads --restart "
    "--init --augment",
    "train-seg": "--data --out --preset --widths --epochs --batch-size --threads --augment",
    "ir": "--dataset --subdir --max-depth --cmap --depth-model --seg-model --depth-mode "
    "--depth-scale --ooi-channel --threads",
    "perception-eval": "--data --usable-range --json --depth-model --seg-model --threads",
    "perception-panel": "--data --out --frames --seed --depth-model --seg-model",
    "label": "--annotator --port --host --prefetch --screenshot",
    "labels stats": "--annotators --json",
    "autolabel": "--target-altitude --search --no-attitude",
    "train-policy": "--out --backbone --profile --epochs --batch-size --lr --device --bf16 "
    "--threads --seed --val-fraction --flip --resume --init --annotator --lam --sigma --cmap "
    "--max-depth",
    "dagger": "--dataset --rounds --out --policy --sites --tanks --eval-sites --steps "
    "--controller --depth-model --seg-model --ooi --backbone --profile --epochs --batch-size "
    "--lr --device --bf16 --threads --seed --ray --ray-cpus",
    "survey": "--scenario --world --controller --out --seed --budget-m --video --fps --models-dir",
    "reproduce": "--profile --out --device --seed --threads --bf16 --ship --tanks "
    "--perception-from --ray --ray-cpus",
    "deploy": "--source --vehicle --dry-run --mode --record --no-camera-record "
    "--connect-timeout --sonar --rate --timeout --heartbeat-timeout --grace --resize --duration "
    "--max-ticks --navigator --alpha --gain-pitch --gain-yaw --gain-surge --gain-heave "
    "--surge-command --pwm-min --pwm-max --signing-key --vehicle-system --law",
    "log check": "--repair --json",
    "ros2": "--image-topic --rate --timeout --grace --navigator --sonar --gain-yaw --pwm-max",
    "sim-vehicle": "--site --connection --frame-port --time-scale --camera-fps --water --seed "
    "--duration --trajectory --sonar --alpha --gain-yaw --surge-command --pwm-min --pwm-max "
    "--signing-key --stream-defaults --prearm-s --frame --position-source",
    "bench render": "--json --frames --warmup --width --height",
    "bench perception": "--depth-model --seg-model --preset --json --frames --warmup --threads "
    "--width --height",
    "bench pipeline": "--backbones --json --frames --warmup --threads --width --height",
}


def run(argv):
    """``uivnav ARGV`` in a fresh interpreter: (exit status, stdout, stderr)."""
    code = "import sys; from uivnav.cli import main; sys.exit(main(sys.argv[1:]))"
    p = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120
    )
    return p.returncode, p.stdout, p.stderr


def flags_in(text: str) -> set[str]:
    return set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*(?:\.[a-z0-9-]+)*", text))


def test_uivnav_alone_prints_help_and_exits_0():
    rc, out, err = run([])
    assert rc == 0 and err == ""
    assert out.startswith("usage: uivnav COMMAND")
    heads = {c.name.split()[0] for c in COMMANDS}
    assert all(re.search(rf"^  {re.escape(h)} ", out, re.M) for h in heads)


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_a_group_alone_lists_its_commands(group, capsys):
    assert main([group]) == 0
    out = capsys.readouterr().out
    assert all(c.name in out for c in COMMANDS if c.name.startswith(group + " "))


def test_the_command_list_is_explicit_and_covers_the_old_commands():
    assert set(ESTABLISHED) == set(NAMES)
    assert len(NAMES) == len(set(NAMES))


@pytest.mark.parametrize("name", NAMES)
def test_help_lists_every_option_with_its_default_and_help(name):
    command = next(c for c in ALL if c.name == name)
    text = help_text(command)
    assert text.startswith(f"usage: uivnav {name}")
    opts = list(options(command))
    every = [f for o in opts for f in o.flags]
    assert len(every) == len(set(every)), f"{name}: two fields make the same option"
    expected = set(every)
    assert flags_in(text) - {"--help"} >= expected
    for o in opts:
        assert o.help, f"{name}: {o.field} has no help text"
    assert text.count("(default:") + text.count("(required)") >= len(opts)


@pytest.mark.parametrize("name", NAMES)
def test_established_options_still_parse_by_name(name):
    command = next(c for c in ALL if c.name == name)
    flags = {f for o in options(command) for f in o.flags}
    assert set(ESTABLISHED[name].split()) <= flags


def _field_paths(cls, prefix=""):
    """Every init field of a config and its nested configs, as dotted paths."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        t = hints[f.name]
        if dataclasses.is_dataclass(t):  # an optional config (ray) is one option
            yield from _field_paths(t, f"{prefix}{f.name}.")
        else:
            yield prefix + f.name


@pytest.mark.parametrize("name", NAMES)
def test_every_config_field_is_an_option_but_the_documented_exclusions(name):
    """A field added to a config is an option at once: the set of options is the set of
    fields, less EXCLUDED (and what the command sets itself)."""
    command = next(c for c in ALL if c.name == name)
    own = set(command.fixed) | {command.record, command.rest}
    want = {
        p
        for p in _field_paths(command.config())
        if not set(p.split(".")) & set(EXCLUDED) and p not in own
    }
    got = {o.field for o in options(command)}
    # fields parsed through another type: ray (→ --ray / --ray-cpus), DAgger's train dict
    got = {re.sub(r"^(.*\.)?ray\.ray(_cpus)?$", r"\1ray", f) for f in got}
    got = {re.sub(r"^train\..*$", "train", f) for f in got}
    want = {re.sub(r"^node\.ros_args$", "", f) for f in want} - {""}
    assert got == want


def test_a_field_added_to_a_config_appears_as_an_option():
    from uivnav.cli.options import Command

    @dataclasses.dataclass(frozen=True)
    class Inner:
        depth_m: float = 2.0  # how deep

    @dataclasses.dataclass(frozen=True)
    class Config:
        speed: int = 1  # how fast
        inner: Inner = dataclasses.field(default_factory=Inner)

    command = Command("x", "x", lambda: Config, lambda cfg: 0)
    assert {o.flags for o in options(command)} == {("--speed",), ("--depth-m",)}
    assert parse(command, ["--depth-m", "3.5"]) == Config(1, Inner(3.5))
    Wider = dataclasses.make_dataclass(
        "Config", [("new_knob", int, dataclasses.field(default=4))], bases=(Config,), frozen=True
    )
    wider = Command("x", "x", lambda: Wider, lambda cfg: 0)
    assert ("--new-knob",) in {o.flags for o in options(wider)}
    assert parse(wider, ["--new-knob", "7"]).new_knob == 7


def test_deploy_has_the_heave_command_the_old_cli_dropped():
    cfg = parse(find(["deploy"])[0], ["--source", "folder:x", "--heave-command", "0.25"])
    assert cfg.loop.pwm.heave_command == 0.25


@pytest.mark.parametrize(
    "argv, message",
    [
        (["benchmark", "--seeds", "x"], "--seeds"),  # does not parse
        (["benchmark", "--seeds", "0"], "seeds must be an integer in 1..1000"),  # __post_init__
        (["benchmark", "--no-such-option"], "unrecognized argument"),
        (["benchmark", "--ray-cpus", "2"], "--ray-cpus needs --ray"),
        (["deploy"], "missing --source"),
        (["deploy", "--source", "x", "--rate", "500"], "rate must be in (0, 100] Hz"),
        (["deploy", "--source", "x", "--pwm-max", "2000"], "pwm_max must be an integer"),
        (["render", "--out", "o", "--scenario", "e_shape", "--start", "1,2"], "--start"),
        (["dataset", "--site-size", "12,x"], "W,H must be floats"),
        (["dataset", "--blender", "--from-video", "v.mp4"], "give one of"),
        (["train-policy"], "missing DATASET_DIR"),
        (["no-such-command"], "unknown command"),
        (["bench", "no-such-target"], "unknown command"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message):
    rc, out, err = run(argv)
    assert rc == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert message in lines[0]


def test_the_recorded_command_is_shlex_join_of_the_arguments():
    argv = ["benchmark", "--scenario", "e_shape", "--out", "runs/a b", "--methods", "bcd,bb"]
    command, _, rest = find(argv)
    assert parse(command, rest).command == shlex.join(["uivnav", *argv])
    argv = ["dagger", "--dataset", "d x", "--ray", "--batch-size", "8"]
    command, _, rest = find(argv)
    cfg = parse(command, rest, ["uivnav", *argv])
    assert cfg.command == shlex.join(["uivnav", *argv]) and cfg.ray.address == "local"
    assert cfg.train["batch_size"] == 8


def test_every_command_that_records_gets_its_own_line():
    for command in ALL:
        if command.record is None:
            continue
        required = [o for o in options(command) if o.default == "(required)"]
        argv = []
        for o in required:
            argv += [o.flags[0], "x"] if o.flags else ["x"]
        try:
            cfg = parse(command, argv)
        except UivnavError:
            continue  # a config that checks its inputs' existence
        assert getattr(cfg, command.record) == shlex.join(["uivnav", *command.name.split(), *argv])


def test_help_exits_0_through_main(capsys):
    assert main(["deploy", "--help"]) == 0
    assert "--heave-command" in capsys.readouterr().out


@pytest.mark.parametrize("flag", ["--from-video", "--from-images", "--blender"])
def test_a_variant_flag_then_help_prints_the_variant_help(flag, capsys):
    assert main(["dataset", flag, "--help"]) == 0  # the flag's value is not --help
    out = capsys.readouterr().out
    assert out.startswith(f"usage: uivnav dataset {flag}")
