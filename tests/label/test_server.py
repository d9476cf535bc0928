"""The labelling API without a browser (FastAPI TestClient)."""

import io
import socket
import warnings

import numpy as np
import pytest
from PIL import Image

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.io.layout import write_ir_stamp
from uivnav.label.labels import LABELS_FILE, LabelStore, read_labels
from uivnav.label.server import LabelServerConfig, bind, create_app
from uivnav.perception.ir import segdepth

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note on httpx versions
    from fastapi.testclient import TestClient


def _client(ds, annotator="alice"):
    return TestClient(create_app(LabelServerConfig(ds, annotator=annotator, port=0)))


def _png(content) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(content)))


def test_state_lists_frames_classes_and_resume(dataset):
    LabelStore(dataset / LABELS_FILE).label("s0_f000", 2, 3, "alice")
    LabelStore(dataset / LABELS_FILE).label("s0_f001", 2, 3, "alice")
    st = _client(dataset).get("/api/state").json()
    assert st["total"] == 5 and st["frame_ids"][0] == "s0_f000"
    assert st["resume"] == 2
    assert st["labels"] == {"s0_f000": [2, 3], "s0_f001": [2, 3]}
    assert st["yaw_labels"][0] == "15° R" and st["yaw_labels"][6] == "15° L"
    assert st["pitch_labels"][0] == "15° up"
    assert st["counts"] == {"alice": 2}
    page = _client(dataset).get("/")
    assert page.status_code == 200 and "UIVNav labeller" in page.text
    assert _client(dataset).get("/static/app.js").status_code == 200


def test_ir_is_computed_from_depth_and_seg_or_read_from_ir(dataset, tmp_path, make_dataset):
    c = _client(dataset)
    ir = _png(c.get("/api/frames/1/ir.png").content)
    depth = np.asarray(Image.open(dataset / "depth" / "s0_f001.png")).astype(np.float32) / 1000
    seg = np.asarray(Image.open(dataset / "seg" / "s0_f001.png"))
    np.testing.assert_array_equal(ir, segdepth(depth, seg))
    rgb = _png(c.get("/api/frames/1/rgb.png").content)
    np.testing.assert_array_equal(rgb, np.asarray(Image.open(dataset / "rgb" / "s0_f001.png")))
    ds2 = make_dataset(tmp_path / "with_ir", n=2, with_ir=True, int_ids=True)
    write_ir_stamp(ds2 / "ir", ["0", "1"], {"source": "test"})  # as `uivnav ir` ends
    c2 = _client(ds2)
    assert c2.get("/api/state").json()["frame_ids"] == ["0", "1"]
    ir2 = _png(c2.get("/api/frames/1/ir.png").content)
    np.testing.assert_array_equal(ir2, np.asarray(Image.open(ds2 / "ir" / "000001.png")))
    assert c.get("/api/frames/99/ir.png").status_code == 404
    assert c.get("/api/frames/0/depth.png").status_code == 404


def test_label_undo_and_two_annotators(dataset):
    c = _client(dataset)
    r = c.post("/api/label", json={"frame_id": "s0_f003", "yaw_class": 6, "pitch_class": 0})
    assert r.status_code == 200 and r.json()["index"] == 3
    r = c.post(
        "/api/label",
        json={"frame_id": "s0_f003", "yaw_class": 1, "pitch_class": 3, "annotator": "bob"},
    )
    assert r.json()["counts"] == {"alice": 1, "bob": 1}
    r = c.post("/api/undo", json={}).json()
    assert (r["frame_id"], r["index"], r["yaw_class"], r["counts"]) == (
        "s0_f003",
        3,
        6,
        {"bob": 1},
    )
    assert c.post("/api/undo", json={}).status_code == 409
    assert c.get("/api/state", params={"annotator": "bob"}).json()["labels"] == {"s0_f003": [1, 3]}
    rows = read_labels(dataset / LABELS_FILE).rows
    assert [(r.annotator, r.source) for r in rows] == [
        ("alice", "human"),
        ("bob", "human"),
        ("alice", "undo"),
    ]


@pytest.mark.parametrize(
    "body, message",
    [
        ({"frame_id": "s0_f000", "yaw_class": 7, "pitch_class": 3}, "yaw_class: Input should be"),
        ({"frame_id": "s0_f000", "yaw_class": 3, "pitch_class": -1}, "pitch_class"),
        ({"frame_id": "s0_f000", "yaw_class": "3", "pitch_class": 3}, "valid integer"),
        ({"frame_id": "s0_f000", "yaw_class": 3}, "pitch_class: Field required"),
        ({"frame_id": "s0_f000", "yaw_class": 3, "pitch_class": 3, "annotator": "a b"}, "a b"),
        (
            {"frame_id": "s0_f000", "yaw_class": 3, "pitch_class": 3, "annotator": "expert"},
            "reserved",
        ),
    ],
)
def test_bad_label_request_is_422_and_writes_nothing(dataset, body, message):
    r = _client(dataset).post("/api/label", json=body)
    assert r.status_code == 422
    assert message in r.json()["detail"]
    assert not (dataset / LABELS_FILE).exists()


def test_unknown_frame_is_404_and_writes_nothing(dataset):
    body = {"frame_id": "zz", "yaw_class": 3, "pitch_class": 3}
    r = _client(dataset).post("/api/label", json=body)
    assert r.status_code == 404 and "zz" in r.json()["detail"]
    assert not (dataset / LABELS_FILE).exists()


def test_corrupt_image_is_reported_and_server_keeps_running(tmp_path, make_dataset):
    ds = make_dataset(tmp_path / "ds", n=3, corrupt=[1])
    c = _client(ds)
    r = c.get("/api/frames/1/ir.png")
    assert r.status_code == 422 and "corrupt" in r.json()["detail"]
    assert c.get("/api/frames/2/ir.png").status_code == 200
    problems = c.get("/api/problems").json()["problems"]
    assert len(problems) == 1 and problems[0].startswith("frame s0_f001: ir skipped")


def test_no_file_outside_the_dataset_is_served(tmp_path, make_dataset):
    ds = make_dataset(tmp_path / "ds", n=2)
    secret = tmp_path / "outside" / "secret.png"
    secret.parent.mkdir()
    Image.new("RGB", (32, 24), (1, 2, 3)).save(secret)
    frames = (ds / "frames.csv").read_text()
    (ds / "frames.csv").write_text(frames.replace("s0_f001", "../../outside/secret"))
    with pytest.raises(UivnavError, match=r"row 2, column frame_id: '\.\./\.\./outside/secret'"):
        create_app(LabelServerConfig(ds, annotator="alice"))
    (ds / "frames.csv").write_text(frames)
    (ds / "rgb" / "s0_f001.png").unlink()
    (ds / "rgb" / "s0_f001.png").symlink_to(secret)  # a link out of the folder
    c = _client(ds)
    r = c.get("/api/frames/1/rgb.png")
    assert r.status_code == 422 and "outside the dataset folder" in r.json()["detail"]
    assert c.get("/api/frames/0/rgb.png").status_code == 200


def test_frames_with_missing_images_are_left_out_and_reported(dataset):
    (dataset / "seg" / "s0_f002.png").unlink()
    st = _client(dataset).get("/api/state").json()
    assert st["total"] == 4 and "s0_f002" not in st["frame_ids"]
    assert st["problems"] == ["frame s0_f002: missing seg/s0_f002.png"]


def test_malformed_labels_file_is_reported_and_good_rows_kept(dataset):
    LabelStore(dataset / LABELS_FILE).label("s0_f000", 2, 3, "alice")
    with (dataset / LABELS_FILE).open("a") as f:
        f.write("s0_f001,3,")
    st = _client(dataset).get("/api/state").json()
    assert st["labels"] == {"s0_f000": [2, 3]}
    assert st["problems"] == ["labels.csv line 3: truncated (no line end), ignored"]


def test_dataset_without_frames_is_an_error(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UivnavError, match="no frames.csv"):
        create_app(LabelServerConfig(empty, annotator="alice"))
    (empty / "frames.csv").write_text("frame_id,world\n")
    with pytest.raises(UivnavError, match="no usable frames"):
        create_app(LabelServerConfig(empty, annotator="alice"))
    (empty / "frames.csv").write_text("frame_id,world\nf0,w\n")
    with pytest.raises(UivnavError, match="missing depth/f0.png, seg/f0.png"):
        create_app(LabelServerConfig(empty, annotator="alice"))
    assert main(["label", str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err.strip().endswith("does not exist")


def test_port_in_use_is_a_one_line_error(dataset, capsys):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        with pytest.raises(UivnavError, match=f"port {port} on 127.0.0.1 is in use"):
            bind("127.0.0.1", port)
        assert main(["label", str(dataset), "--annotator", "alice", "--port", str(port)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "in use" in err
    finally:
        busy.close()


def test_config_rejects_bad_values(dataset):
    with pytest.raises(UivnavError, match="port"):
        LabelServerConfig(dataset, annotator="alice", port=70000)
    with pytest.raises(UivnavError, match="reserved"):
        LabelServerConfig(dataset, annotator="expert")
    with pytest.raises(UivnavError, match="annotator name"):
        LabelServerConfig(dataset, annotator="")
