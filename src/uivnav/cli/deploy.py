"""Deployment commands: ``deploy`` (a vehicle over MAVLink), ``ros2`` (the node) and
``sim-vehicle`` (the ArduSub emulator)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uivnav.cli.options import EXCLUDE, Command, Opt

if TYPE_CHECKING:  # imported by _ros2_config(), not for `uivnav --help`
    from uivnav.deploy.ros2_node import Ros2Config


def _loop_options():
    """The deploy loop's and the PWM law's established option names (docs/deployment.md)."""
    from uivnav.deploy.loop import LoopConfig

    return {
        LoopConfig: {
            "rate_hz": Opt(name="rate"),
            "frame_timeout_s": Opt(name="timeout"),
            "heartbeat_timeout_s": Opt(name="heartbeat-timeout"),
            "grace_s": Opt(name="grace"),
            "duration_s": Opt(name="duration"),
        }
    }


def _exit(summary) -> int:
    print(
        f"deploy: {summary.reason} after {summary.ticks} ticks, {summary.commands} commands, "
        f"{len(summary.failsafes)} failsafe(s) in {summary.duration_s:.1f} s",
        file=sys.stderr,
    )
    if summary.ok:
        return 0
    return 130 if summary.reason == "interrupted" else 1


def _deploy_config():
    from uivnav.deploy.loop import DeployConfig

    return DeployConfig


def _deploy_options():
    from uivnav.deploy.loop import DeployConfig

    return {
        **_loop_options(),
        DeployConfig: {
            "record_camera": Opt(name="camera-record"),
            "connect_timeout_s": Opt(name="connect-timeout"),
        },
    }


def _deploy(cfg) -> int:
    from uivnav.deploy.loop import deploy

    return _exit(deploy(cfg))


@dataclass(frozen=True)
class Ros2Args:
    """``uivnav ros2 [OPTIONS] [-- ROS ARGUMENTS]``."""

    node: Ros2Config
    navigator: str = "default"  # default: the shipped Navigator; hold: straight and level
    ros_args: tuple[str, ...] = ()  # arguments for rclpy after --, e.g. --ros-args


def _ros2_config():
    from uivnav.deploy import ros2_node

    globals()["Ros2Config"] = ros2_node.Ros2Config  # resolves Ros2Args.node
    return Ros2Args


def _ros2_options():
    from uivnav.deploy.ros2_node import Ros2Config

    return {**_loop_options(), Ros2Config: {"ros_args": EXCLUDE}}


def _ros2(args) -> int:
    from dataclasses import replace

    from uivnav.deploy.loop import make_navigator
    from uivnav.deploy.ros2_node import run_ros2

    cfg = replace(args.node, ros_args=args.ros_args)
    navigator = make_navigator(args.navigator, cfg.loop)
    return _exit(run_ros2(cfg, navigator))


def _sim_config():
    from uivnav.deploy.sim_vehicle import SimServeConfig

    return SimServeConfig


def _sim_options():
    from uivnav.deploy.sim_vehicle import SimServeConfig

    return {SimServeConfig: {"duration_s": Opt(name="duration")}}


def _sim(cfg) -> int:
    import json

    from uivnav.deploy.sim_vehicle import serve

    print(json.dumps(serve(cfg), indent=2))
    return 0


COMMANDS = (
    Command(
        "deploy",
        "fly the Navigator on a vehicle (MAVLink/ArduSub or dry run) with failsafes",
        _deploy_config,
        _deploy,
        description="Camera frames → Navigator → PWM law → vehicle at a fixed rate. Failsafes: "
        "stale frame, lost heartbeat, navigator error or Ctrl-C → neutral PWM at once, disarm "
        "after --grace. PWM = 1500 µs + k·c·α per DOF, clamped to --pwm-min..--pwm-max. "
        "Example: uivnav deploy --source sim:127.0.0.1:8090 "
        "--vehicle mavlink:udpin:127.0.0.1:14550 --record run.mcap",
        options=_deploy_options,
    ),
    Command(
        "ros2",
        "ROS 2 node: sensor_msgs/Image in, action / cmd_vel / IR / status out",
        _ros2_config,
        _ros2,
        description="Node 'uivnav' (needs the ros2 extra). Publishes /uivnav/action, "
        "/uivnav/cmd_vel, /uivnav/ir, /uivnav/status. Example: uivnav ros2 --image-topic "
        "/camera/image_raw -- --ros-args -p rate_hz:=0.5",
        options=_ros2_options,
        rest="ros_args",
    ),
    Command(
        "sim-vehicle",
        "a simulated BlueROV2 speaking ArduSub MAVLink, serving camera frames",
        _sim_config,
        _sim,
        description="Emulates ArduSub over MAVLink (heartbeat, modes, arming, RC override, its "
        "usual telemetry at its usual rates, a small parameter set) and moves the simulated "
        "vehicle; frames on http://127.0.0.1:PORT/frame. A ground station such as MAVProxy or "
        "QGC can connect. Example: uivnav sim-vehicle --site grid_world --connection "
        "udpout:127.0.0.1:14550 --frame-port 8090",
        options=_sim_options,
    ),
)
