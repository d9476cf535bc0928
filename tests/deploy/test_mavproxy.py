"""MAVProxy, a real ground station, against sim-vehicle on 127.0.0.1: it reads the mode, the
armed state, the RC channels and the parameters, and its mode / arm / rc commands are obeyed.

MAVProxy runs headless (no console, map or terminal: its commands come on a pipe to stdin, its
output is read back), bounded by timeouts throughout.
"""

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.sim.camera import CameraConfig

MODULES = "link,mode,arm,rc,param,cmdlong,battery"


def mavproxy_script() -> Path | None:
    path = Path(sys.executable).with_name("mavproxy.py")
    return path if path.is_file() else None


class MavProxy:
    """One MAVProxy process; ``send`` a command, ``expect`` a regex in its output."""

    def __init__(self, port: int, home: Path) -> None:
        script = mavproxy_script()
        if script is None:
            pytest.skip("MAVProxy is not installed (the test extra pins it)")
        argv = [sys.executable, str(script), f"--master=udpin:127.0.0.1:{port}", "--no-state"]
        argv += [f"--default-modules={MODULES}", f"--state-basedir={home}"]
        env = {**os.environ, "HOME": str(home), "PYTHONUNBUFFERED": "1"}
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            cwd=home,
            env=env,
            text=True,
        )
        self.out = ""
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._lock:
                self.out += line

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 10.0, after: int = 0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                found = re.search(pattern, self.out[after:])
            if found:
                return found
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n{self.out}")

    def mark(self) -> int:
        with self._lock:
            return len(self.out)

    def close(self) -> None:
        """End of input is MAVProxy's quit; killed if it does not go within 10 s."""
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def sim(half_ooi_site, udp_port):
    cfg = SimVehicleConfig(
        connection=f"udpout:127.0.0.1:{udp_port}",
        frame_port=0,
        camera=CameraConfig(width=32, height=24),
        stream_defaults=True,  # MAVProxy asks for streams only every 15 s
    )
    with SimVehicle(half_ooi_site, cfg) as s:
        s.gcs_port = udp_port
        yield s


def test_mavproxy_reads_mode_armed_state_and_rc_channels(sim, tmp_path):
    mp = MavProxy(sim.gcs_port, tmp_path)
    try:
        try:
            mp.expect(r"Detected vehicle 1:1", timeout=60.0)  # imports take a while
        except AssertionError:
            if mp.proc.poll() is not None:
                pytest.skip(f"MAVProxy cannot start headless here:\n{mp.out[-2000:]}")
            raise
        mp.expect(r"Mode MANUAL")
        mark = mp.mark()
        mp.send("status HEARTBEAT")
        hb = mp.expect(r"HEARTBEAT \{type : 12, autopilot : 3, base_mode : (\d+), ", after=mark)
        assert not int(hb.group(1)) & 128  # not armed

        mp.send("mode ALT_HOLD")
        mp.expect(r"Mode ALT_HOLD", after=mark)
        assert sim.custom_mode == 2
        mp.send("arm throttle")
        mp.expect(r"\bARMED\b", after=mark)
        assert sim.armed

        mark = mp.mark()
        mp.send("rc 5 1650")
        mp.send("rc 4 1400")
        deadline = time.monotonic() + 10.0
        while sim.channels[3:5] != [1400, 1650] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.7)  # one RC_CHANNELS period (2 Hz) after the override took
        mp.send("status RC_CHANNELS")
        rc = mp.expect(r"RC_CHANNELS \{[^}]*chan4_raw : (\d+), chan5_raw : (\d+)", after=mark)
        assert rc.groups() == ("1400", "1650")
        mp.send("status SYS_STATUS")
        batt = mp.expect(r"SYS_STATUS \{[^}]*voltage_battery : (\d+), current_battery : (\d+)")
        assert 13_600 <= int(batt.group(1)) <= 16_800 and int(batt.group(2)) > 100

        mark = mp.mark()
        mp.send("param fetch")
        mp.expect(r"Received (\d+) parameters", timeout=15.0, after=mark)
        mp.send("param show SYSID_MYGCS")
        mp.expect(r"SYSID_MYGCS\s+255", after=mark)

        mark = mp.mark()
        mp.send("disarm")
        mp.expect(r"\bDISARMED\b", after=mark)
        assert not sim.armed
    finally:
        mp.close()
