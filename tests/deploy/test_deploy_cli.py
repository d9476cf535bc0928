import json
import socket

import numpy as np
import pytest
from deploy_fakes import free_port
from PIL import Image

from uivnav.cli import main
from uivnav.deploy.recording import read_recording
from uivnav.sim.world import save_site


def images(folder, n, size=(160, 120)):
    folder.mkdir()
    for i in range(n):
        Image.fromarray(np.full((size[1], size[0], 3), 40 * i, np.uint8)).save(folder / f"{i}.png")
    return folder


def test_deploy_folder_dry_run_records(tmp_path, capsys):
    folder = images(tmp_path / "frames", 3)
    rec = tmp_path / "run.mcap"
    argv = ["deploy", "--source", f"folder:{folder}", "--vehicle", "dry-run", "--navigator", "hold"]
    code = main(argv + ["--rate", "10", "--record", str(rec), "--grace", "0.1"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "deploy: source ended" in err
    ticks = read_recording(rec)["/uivnav/tick"]
    assert 2 <= len(ticks) <= 4 and ticks[0]["yaw_class"] == 3 and ticks[0]["pwm"]["surge"] == 1600


def test_deploy_wrong_size_is_a_clear_error(tmp_path, capsys):
    folder = images(tmp_path / "frames", 1, size=(64, 48))
    code = main(["deploy", "--source", f"folder:{folder}", "--navigator", "hold"])
    assert code == 2
    assert "error: frame is 64×48 px but the navigator expects 160×120" in capsys.readouterr().err


def test_deploy_unreachable_vehicle_is_a_clear_error(tmp_path, capsys):
    folder = images(tmp_path / "frames", 1)
    port = free_port()
    argv = ["deploy", "--source", f"folder:{folder}", "--navigator", "hold"]
    argv += ["--vehicle", f"mavlink:udpin:127.0.0.1:{port}", "--connect-timeout", "0.5"]
    assert main(argv) == 2
    assert (
        "error: no vehicle heartbeat (ArduSub, system 1) on 'udpin:127.0.0.1:"
        in capsys.readouterr().err
    )


def test_deploy_dead_camera_url_is_a_clear_error(capsys):
    port = free_port(socket.SOCK_STREAM)
    argv = ["deploy", "--source", f"http://127.0.0.1:{port}/cam.mjpg", "--navigator", "hold"]
    assert main(argv) == 2
    assert "error: OpenCV cannot open video source" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--vehicle", "serial-thing"], "must be 'dry-run' or 'mavlink:CONNECTION'"),
        (["--vehicle", "mavlink:bogus"], "must start with one of"),
        (["--rate", "0"], "rate must be in (0, 100]"),
        (["--gain-yaw", "nan"], "gain_yaw must be a finite number"),
        (["--pwm-max", "2000"], "pwm_max must be an integer in [1100, 1900]"),
    ],
)
def test_deploy_bad_arguments(argv, message, capsys):
    assert main(["deploy", "--source", "folder:/nonexistent", "--navigator", "hold"] + argv) == 2
    assert message in capsys.readouterr().err


def test_sim_vehicle_cli_writes_trajectory(tmp_path, capsys, half_ooi_site):
    site = save_site(half_ooi_site, tmp_path / "half.yaml")
    out = tmp_path / "traj.json"
    argv = ["sim-vehicle", "--site", str(site), "--frame-port", "0", "--duration", "0.5"]
    argv += ["--connection", f"udpout:127.0.0.1:{free_port()}", "--trajectory", str(out)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "deploy --source sim:127.0.0.1:" in captured.err
    assert json.loads(captured.out)["steps"] == 0  # never armed: it did not move
    doc = json.loads(out.read_text())
    assert doc["site"] == "half" and doc["trajectory"] and not doc["trajectory"][-1]["armed"]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def test_sim_vehicle_cli_bad_connection(capsys):
    assert main(["sim-vehicle", "--connection", "tcp:127.0.0.1:1"]) == 2
    assert "must start with one of udpout:, udpin:, tcpin:" in one_error_line(capsys)


@pytest.mark.parametrize(
    "conn", ["udpout:127.0.0.1:99999", "udpin:127.0.0.1:99999", "udpin:0.0.0.0:70000"]
)
def test_sim_vehicle_cli_port_out_of_range(conn, capsys):
    assert main(["sim-vehicle", "--connection", conn, "--frame-port", "0"]) == 2
    assert "is out of range 1..65535" in one_error_line(capsys)


def test_sim_vehicle_cli_unresolvable_host(capsys, half_ooi_site, tmp_path):
    site = save_site(half_ooi_site, tmp_path / "half.yaml")
    argv = ["sim-vehicle", "--site", str(site), "--frame-port", "0", "--duration", "5"]
    assert main(argv + ["--connection", "udpout:nohost.invalid:1"]) == 2
    assert "cannot resolve host 'nohost.invalid'" in one_error_line(capsys)


def test_sim_vehicle_cli_never_exits_0_after_its_mavlink_thread_dies(
    capsys, half_ooi_site, tmp_path, monkeypatch
):
    from uivnav.deploy.sim_vehicle import SimVehicle

    def broken(self):
        raise RuntimeError("boom")

    monkeypatch.setattr(SimVehicle, "_send_heartbeat", broken)
    site = save_site(half_ooi_site, tmp_path / "half.yaml")
    argv = ["sim-vehicle", "--site", str(site), "--frame-port", "0", "--duration", "20"]
    argv += ["--connection", f"udpout:127.0.0.1:{free_port()}"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()  # the start banner, then the error
    assert err[1:] == ["error: sim-vehicle stopped: the MAVLink thread failed: RuntimeError: boom"]


@pytest.mark.parametrize(
    "vehicle, message",
    [
        ("mavlink:udpin:127.0.0.1:99999", "port 99999 is out of range 1..65535"),
        ("mavlink:udpin:0.0.0.0:70000", "port 70000 is out of range 1..65535"),
        ("mavlink:udpout:127.0.0.1:99999", "port 99999 is out of range 1..65535"),
        ("mavlink:udpout:nohost.invalid:1", "cannot resolve host 'nohost.invalid'"),
        ("mavlink:/dev/serial/by-id/usb-Not_Plugged_In-if00", "does not exist"),
    ],
)
def test_deploy_bad_mavlink_links_are_one_line_errors(vehicle, message, tmp_path, capsys):
    folder = images(tmp_path / "frames", 1)
    argv = ["deploy", "--source", f"folder:{folder}", "--navigator", "hold", "--vehicle", vehicle]
    assert main(argv + ["--connect-timeout", "0.5"]) == 2
    assert message in one_error_line(capsys)


def test_only_the_sim_vehicle_imports_the_simulator():
    """DESIGN.md: deploy/ imports policy, never sim (the simulated vehicle excepted)."""
    import ast
    from pathlib import Path

    import uivnav.deploy

    for path in Path(uivnav.deploy.__file__).parent.glob("*.py"):
        if path.name == "sim_vehicle.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any(n.startswith("uivnav.sim") for n in names), (path.name, names)
