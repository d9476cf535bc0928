import math

import numpy as np
import pytest
from mcap.reader import make_reader

from uivnav.deploy.pwm import PwmCommand
from uivnav.deploy.recording import (
    Recorder,
    check_recording,
    decode_image,
    read_recording,
    repair_recording,
)
from uivnav.deploy.vehicle import DryRunVehicle
from uivnav.errors import UivnavError

RGB = np.random.default_rng(1).integers(0, 256, (12, 16, 3), dtype=np.uint8)


def test_recorder_round_trip(tmp_path):
    path = tmp_path / "sub" / "r.mcap"
    with Recorder(path, record_camera=False) as rec:
        rec.tick({"tick": 0, "frame_age_s": math.inf, "attitude": (0.1, math.nan)}, RGB, RGB)
        rec.event("warning", "failsafe: test")
        # written in place and handed to the OS at once: readable while the run goes on
        assert read_recording(path)["/uivnav/event"][0]["message"] == "failsafe: test"
    assert sorted(p.name for p in path.parent.iterdir()) == ["r.mcap"]
    msgs = read_recording(path)
    assert "/uivnav/camera" not in msgs
    assert np.array_equal(decode_image(msgs["/uivnav/ir"][0]), RGB)  # PNG is lossless
    tick = msgs["/uivnav/tick"][0]
    assert tick["frame_age_s"] is None and tick["attitude"] == [0.1, None]
    assert msgs["/uivnav/event"] == [{"level": "warning", "message": "failsafe: test"}]


def test_recorder_errors(tmp_path):
    with pytest.raises(UivnavError, match="must end in .mcap"):
        Recorder(tmp_path / "r.bag")
    with pytest.raises(UivnavError, match="does not exist"):
        read_recording(tmp_path / "none.mcap")
    (tmp_path / "text.mcap").write_text("not mcap\n")
    with pytest.raises(UivnavError, match="is not an MCAP file"):
        read_recording(tmp_path / "text.mcap")
    (tmp_path / "dir.mcap").mkdir()
    with pytest.raises(UivnavError, match="exists and is not a file"):
        Recorder(tmp_path / "dir.mcap").__enter__()


def test_a_clean_close_writes_the_summary_a_seeking_reader_uses(tmp_path):
    path = tmp_path / "r.mcap"
    with Recorder(path, record_camera=False) as rec:
        rec.event("info", "armed")
        for i in range(3):
            rec.tick({"tick": i}, None, RGB)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        # one indexed chunk per tick and per event: what a crash cannot tear apart
        assert len(summary.chunk_indexes) == 4 and summary.statistics.message_count == 7
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        ticks = [m.data for _, ch, m in reader.iter_messages(topics="/uivnav/tick")]
    assert [b'{"tick": 0}', b'{"tick": 1}', b'{"tick": 2}'] == ticks
    report = check_recording(path)
    assert report["state"] == "closed" and report["summary"] and report["torn_bytes"] == 0
    assert repair_recording(path)["repaired"] is None  # nothing to do


def test_an_earlier_recording_of_the_same_name_is_kept(tmp_path, caplog):
    path = tmp_path / "run.mcap"
    for flight in range(3):
        with Recorder(path) as rec:
            rec.event("info", f"flight {flight}")
    assert "kept the earlier" in caplog.text and rec.kept == tmp_path / "run.2.mcap"
    names = {"run.mcap": "flight 2", "run.1.mcap": "flight 0", "run.2.mcap": "flight 1"}
    for name, message in names.items():
        assert read_recording(tmp_path / name)["/uivnav/event"][0]["message"] == message


def test_a_cut_anywhere_keeps_every_tick_but_at_most_the_last(tmp_path):
    """What a crash or a power cut leaves: the file cut at any byte still reads, with every
    tick whose chunk was written whole and never half of one."""
    path, cut_path = tmp_path / "r.mcap", tmp_path / "cut.mcap"
    ends = []  # the file's size after each tick: where its chunk and index end
    with Recorder(path) as rec:
        for i in range(6):
            rec.tick({"tick": i}, RGB, RGB)
            ends.append(path.stat().st_size)
    data = path.read_bytes()
    cuts = [8, *ends, *np.random.default_rng(3).integers(9, len(data), 30)]
    for cut in cuts:
        cut_path.write_bytes(data[:cut])
        msgs = read_recording(cut_path)
        ticks = [t["tick"] for t in msgs.get("/uivnav/tick", [])]
        whole = sum(end <= cut for end in ends)
        assert ticks == list(range(len(ticks))) and whole <= len(ticks) <= whole + 1, cut
        assert len(msgs.get("/uivnav/ir", [])) == len(ticks)  # a tick is whole or not there
        report = check_recording(cut_path)
        assert report["state"] in ("unclosed", "torn") and report["ticks"] == len(ticks)
        assert (report["torn_bytes"] > 0) == (report["state"] == "torn"), cut
        if cut in (8, *ends):
            assert report["state"] == "unclosed"
    fixed = repair_recording(cut_path)  # the last random cut
    assert fixed["state"] == "closed" and fixed["repaired"]["dropped_bytes"] > 0
    assert read_recording(cut_path) == msgs


def test_dry_run_vehicle_context_always_ends_safe():
    veh = DryRunVehicle()
    with pytest.raises(RuntimeError):
        with veh:
            veh.arm()
            veh.send_pwm(PwmCommand(yaw=1700))
            raise RuntimeError("crash inside")
    assert veh.sent[-1][1].is_neutral and not veh.overriding and not veh.status().armed
    assert veh.events[-3:] == ["disarm", "release", "disconnect"]


def test_a_recording_being_written_is_not_moved_aside(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path) as first:
        first.event("info", "flying")
        with pytest.raises(UivnavError, match="being written by another run now"):
            Recorder(path).__enter__()
    assert path.is_file() and not (tmp_path / "run.1.mcap").exists()
