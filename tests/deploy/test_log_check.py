"""``uivnav log check``: a flight killed at a random tick is read, reported and repaired."""

import json
import re
import signal
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest
import zstandard
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from uivnav.cli import main
from uivnav.deploy.recording import Recorder

# the real Recorder in a loop at about 100 Hz, a failsafe event now and then
CHILD = """
import sys, time
import numpy as np
from uivnav.deploy.recording import Recorder
rgb = np.full((12, 16, 3), 7, np.uint8)
with Recorder(sys.argv[1]) as rec:
    rec.event("info", "armed")
    for i in range(3000):
        rec.tick({"tick": i, "state": "run"}, rgb, rgb)
        if i % 4 == 3:
            rec.event("warning", f"failsafe: test {i}")
        print(i, flush=True)
        time.sleep(0.005)
"""


def killed_flight(path, seed: int) -> int:
    """Record in a child process and SIGKILL it at a random tick; the last tick it finished."""
    rng = np.random.default_rng(seed)
    kill_at = int(rng.integers(3, 40))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE)
    pause = rng.uniform(0, 0.006)  # into its sleep or next tick
    kill_on_line(proc, proc.stdout, lambda line: int(line) == kill_at, pause)
    return kill_at


def kill_on_line(proc, lines, is_it, pause: float = 0.0) -> None:
    """SIGKILL ``proc`` ``pause`` s after the first of its output ``lines`` that ``is_it``
    (a watchdog kills it after 60 s whatever happens)."""
    watchdog = threading.Timer(60, proc.kill)
    watchdog.start()
    try:
        for line in lines:
            if is_it(line):
                threading.Event().wait(pause)
                proc.send_signal(signal.SIGKILL)
                break
    finally:
        watchdog.cancel()
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL


def mcap_messages(reader) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) the mcap library reads, in file order, up to a torn end."""
    out = []
    try:
        for _schema, channel, m in reader.iter_messages(log_time_order=False):
            out.append((channel.topic, m.log_time, m.data))
    except (McapError, struct.error, zstandard.ZstdError):  # the file's end without a footer
        pass
    return out


def check(capsys, *argv) -> dict:
    assert main(["log", "check", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_a_flight_killed_at_a_random_tick_is_read_checked_and_repaired(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    done = killed_flight(path, seed=11)
    with open(path, "rb") as fh:
        torn = mcap_messages(NonSeekingReader(fh))
    ticks = [json.loads(d)["tick"] for t, _, d in torn if t == "/uivnav/tick"]
    assert ticks == list(range(len(ticks))) and len(ticks) >= done + 1

    report = check(capsys, str(path))
    assert report["state"] in ("unclosed", "torn") and not report["summary"]
    assert report["ticks"] == len(ticks) and report["messages"] == len(torn)
    assert report["failsafes"] == sum(t == "/uivnav/event" for t, _, _ in torn) - 1
    assert main(["log", "check", str(path)]) == 0
    assert "not closed (killed or lost power)" in capsys.readouterr().out

    fixed = check(capsys, str(path), "--repair")
    assert fixed["state"] == "closed" and fixed["repaired"]["messages"] == len(torn)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary().chunk_indexes  # a seeking reader uses the index
        assert mcap_messages(reader) == torn
    assert check(capsys, str(path), "--repair")["repaired"] is None


def test_the_text_report_names_state_channels_and_events(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    with Recorder(path, record_camera=False) as rec:
        rec.event("warning", "failsafe: stale frame → neutral PWM")
        rec.tick({"tick": 0}, None, None)
    assert main(["log", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 messages, 1 ticks (0–0)" in out and "state: closed cleanly" in out
    assert re.search(r"/uivnav/tick +1  uivnav\.Tick \(json\)", out)
    assert "events: 1, 1 failsafe(s)" in out and "warning: failsafe: stale frame" in out


def test_a_file_being_recorded_is_reported_and_left_alone(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        rec.tick({"tick": 0}, None, None)
        assert check(capsys, str(path))["state"] == "recording"
        assert main(["log", "check", str(path), "--repair"]) == 2
        assert "is being recorded now" in capsys.readouterr().err
    assert check(capsys, str(path))["state"] == "closed"


@pytest.mark.parametrize(
    "content, message",
    [(None, "does not exist"), (b"", "is empty"), (b"ts,x\n1,2\n", "is not an MCAP file")],
)
def test_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "run.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main(["log", "check", str(path), "--repair"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
    assert [p.name for p in tmp_path.iterdir()] == ([] if content is None else ["run.mcap"])


def test_a_loopback_flight_killed_at_a_random_tick_keeps_every_tick_but_the_last(
    half_ooi_site, tmp_path, capsys
):
    """``uivnav deploy`` flying the emulator over MAVLink, SIGKILLed at a seeded random tick."""
    from deploy_fakes import free_port, loopback_sim

    path = tmp_path / "flight.mcap"
    port = free_port()
    kill_at = int(np.random.default_rng(3).integers(3, 10))
    code = "import sys; from uivnav.cli import main; sys.exit(main(sys.argv[1:]))"
    with loopback_sim(half_ooi_site, port) as sim:
        argv = ["deploy", "--source", f"sim:127.0.0.1:{sim.frame_port}", "--resize"]
        argv += ["--vehicle", f"mavlink:udpin:127.0.0.1:{port}", "--navigator", "hold"]
        argv += ["--rate", "5", "--record", str(path)]
        proc = subprocess.Popen(
            [sys.executable, "-c", code, *argv], stderr=subprocess.PIPE, text=True
        )

        def is_the_tick(line):  # the status line, one per tick, before it is recorded
            match = re.search(r"tick +(\d+) ", line)
            return match is not None and int(match.group(1)) == kill_at

        kill_on_line(proc, proc.stderr, is_the_tick)
    with open(path, "rb") as fh:
        kept = mcap_messages(NonSeekingReader(fh))
    ticks = [json.loads(d)["tick"] for t, _, d in kept if t == "/uivnav/tick"]
    assert ticks == list(range(len(ticks))) and len(ticks) >= kill_at  # all but the last
    assert check(capsys, str(path))["state"] in ("unclosed", "torn")
