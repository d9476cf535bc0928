import socket
import time

import cv2
import numpy as np
import pytest
from deploy_fakes import free_port
from PIL import Image

from uivnav.deploy.sources import (
    BlueOSSource,
    FolderSource,
    OpenCVSource,
    SimFrameSource,
    blueos_pipeline,
    conform_frame,
    gstreamer_available,
    make_source,
)
from uivnav.errors import UivnavError


def wait_frame(src, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = src.read()
        if got is not None:
            return got
        time.sleep(0.01)
    raise AssertionError("no frame")


def test_conform_passes_the_right_size_through():
    rgb = np.zeros((24, 32, 3), np.uint8)
    assert conform_frame(rgb, 32, 24, resize=False) is rgb


def test_conform_rejects_wrong_sizes_and_types():
    with pytest.raises(UivnavError, match="64×24 px but the navigator expects 32×24"):
        conform_frame(np.zeros((24, 64, 3), np.uint8), 32, 24, resize=False)
    with pytest.raises(UivnavError, match="uint8"):
        conform_frame(np.zeros((24, 32, 3), np.float32), 32, 24, resize=False)
    with pytest.raises(UivnavError, match="H×W×3"):
        conform_frame(np.zeros((24, 32), np.uint8), 32, 24, resize=True)


def test_resize_centre_crops_to_the_aspect_ratio():
    wide = np.zeros((90, 160, 3), np.uint8)  # 16:9
    wide[:, :20] = 255  # a bright left margin that the 4:3 crop must cut away
    out = conform_frame(wide, 32, 24, resize=True)
    assert out.shape == (24, 32, 3) and out.max() == 0
    tall = np.zeros((200, 100, 3), np.uint8)
    tall[:40] = 255
    assert conform_frame(tall, 32, 24, resize=True).max() == 0


def test_folder_source_paces_and_finishes(tmp_path):
    for i in range(3):
        Image.fromarray(np.full((24, 32, 3), 50 * i, np.uint8)).save(tmp_path / f"f{i:02d}.png")
    (tmp_path / "notes.txt").write_text("ignored")
    src = FolderSource(tmp_path, fps=20.0)
    with src:
        _, first = wait_frame(src)
        assert first.max() == 0 and not src.finished
        time.sleep(0.2)
        assert src.finished and src.read() is None


def test_folder_errors(tmp_path):
    with pytest.raises(UivnavError, match="does not exist"):
        FolderSource(tmp_path / "nope").open()
    with pytest.raises(UivnavError, match="holds no"):
        FolderSource(tmp_path).open()
    (tmp_path / "bad.png").write_bytes(b"not a png")
    src = FolderSource(tmp_path)
    src.open()
    with pytest.raises(UivnavError, match="not readable"):
        src.read()


def test_video_file_is_replayed_then_finished(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (32, 24))
    for _ in range(5):
        writer.write(np.full((24, 32, 3), (0, 0, 200), np.uint8))  # BGR red
    writer.release()
    src = OpenCVSource(str(path))
    with src:
        _, rgb = wait_frame(src)
        assert rgb.shape == (24, 32, 3) and rgb[..., 0].mean() > 150  # came back as RGB red
        deadline = time.monotonic() + 3.0
        while not src.finished and time.monotonic() < deadline:
            time.sleep(0.02)
        assert src.finished


def test_missing_file_and_dead_url_are_clear_errors(tmp_path):
    with pytest.raises(UivnavError, match="does not exist"):
        OpenCVSource(str(tmp_path / "none.mp4")).open()
    port = free_port(socket.SOCK_STREAM)
    t0 = time.monotonic()
    with pytest.raises(UivnavError, match="cannot open video source"):
        OpenCVSource(f"http://127.0.0.1:{port}/stream.mjpg").open()
    assert time.monotonic() - t0 < 5.0


def test_blueos_needs_gstreamer():
    assert "udpsrc port=5601" in blueos_pipeline(5601)
    if gstreamer_available():
        pytest.skip("this OpenCV has GStreamer; the error path is not reachable")
    with pytest.raises(UivnavError, match="GStreamer"):
        BlueOSSource().open()


def test_sim_source_without_a_server_is_a_clear_error():
    port = free_port(socket.SOCK_STREAM)
    with pytest.raises(UivnavError, match="no sim-vehicle camera"):
        SimFrameSource("127.0.0.1", port).open()


def test_make_source_specs(tmp_path):
    s = make_source("sim:127.0.0.1:9001")
    assert isinstance(s, SimFrameSource) and (s.host, s.port) == ("127.0.0.1", 9001)
    assert make_source("sim:9002").port == 9002
    assert isinstance(make_source(f"folder:{tmp_path}", fps=2.0), FolderSource)
    assert make_source("blueos:5601").port == 5601
    assert make_source("0").spec == 0
    for bad in ("sim:host:port", "blueos:x", " "):
        with pytest.raises(UivnavError):
            make_source(bad)
