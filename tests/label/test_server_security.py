"""The labelling server's guards: the Host allow-list (DNS rebinding), the request body limit,
a colormap checked before the server starts, and an ``ir/`` used only when its stamp matches."""

import hashlib
import http.client
import io
import json
import socket
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import uivnav
from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.io.layout import IR_STAMP
from uivnav.label.labels import LABELS_FILE
from uivnav.label.server import (
    BackgroundServer,
    HostGuard,
    LabelServerConfig,
    create_app,
    host_name,
)
from uivnav.perception.ir import SUGGESTED_CMAPS

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note on httpx versions
    from fastapi.testclient import TestClient

BIG = 5_000_000  # bytes: beyond the default limit of 1 MiB
LABEL = {"frame_id": "s0_f000", "yaw_class": 1, "pitch_class": 2}


def _request(port, method, path, host=None, body=None, chunked=False, headers=None):
    """(status, JSON or text body) of one request to 127.0.0.1:port; ``host`` replaces the
    Host header."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    sent = {**(headers or {}), **({} if host is None else {"Host": host})}
    try:
        conn.request(method, path, body=body, headers=sent, encode_chunked=chunked)
        r = conn.getresponse()
        data = r.read()
    finally:
        conn.close()
    is_json = r.getheader("content-type", "").startswith("application/json")
    return r.status, json.loads(data) if is_json else data.decode()


def _raw(port, request: bytes) -> bytes:
    """The server's whole reply to ``request`` sent as is (it closes the connection)."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(request)
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    return reply


def _port(srv) -> int:
    return srv.sock.getsockname()[1]


def test_foreign_host_is_400_and_local_names_are_200(dataset):
    cfg = LabelServerConfig(dataset, annotator="alice", port=0, allow_host=("Lab-PC.",))
    with BackgroundServer(cfg) as srv:
        port = _port(srv)
        for host in (
            "127.0.0.1",
            f"127.0.0.1:{port}",
            "localhost",
            f"LocalHost:{port}",
            "localhost.:9000",  # an SSH tunnel's own port
            "[::1]",
            f"[::1]:{port}",
            "lab-pc:8080",
        ):
            assert _request(port, "GET", "/api/state", host)[0] == 200, host
        for host in ("evil.example", f"evil.example:{port}", "127.0.0.1.nip.io"):
            status, body = _request(port, "GET", "/api/state", host)
            assert status == 400, host
            name = host.partition(":")[0]
            assert f"host {host!r} is not allowed" in body["detail"]
            assert body["detail"].endswith(f"--allow-host {name}")
        status, body = _request(port, "GET", "/api/state", "localhost:x")
        assert status == 400 and body["detail"] == "Host header 'localhost:x' is malformed"
        status, body = _request(port, "POST", "/api/label", "evil.example", json.dumps(LABEL))
        assert status == 400 and not (dataset / LABELS_FILE).exists()
        reply = _raw(port, b"GET /api/state HTTP/1.0\r\n\r\n")  # 1.0 may leave Host out
        assert reply.startswith(b"HTTP/1.1 400") and b"needs one Host header" in reply


def test_any_address_also_allows_ip_addresses_and_this_machines_name(dataset):
    local = HostGuard(None, LabelServerConfig(dataset, annotator="alice", host="127.0.0.1"))
    every = HostGuard(None, LabelServerConfig(dataset, annotator="alice", host="0.0.0.0"))
    me = host_name(socket.gethostname())
    assert every.allowed("192.168.1.20") and every.allowed("fe80::1") and every.allowed(me)
    assert not local.allowed("192.168.1.20") and not local.allowed("evil.example")
    assert not every.allowed("evil.example") and not every.allowed(None)
    bound = HostGuard(None, LabelServerConfig(dataset, annotator="alice", host="10.1.2.3"))
    assert bound.allowed("10.1.2.3") and bound.allowed("localhost")
    assert not bound.allowed("10.1.2.4")


def test_host_name_parsing():
    assert host_name("LocalHost.:8765") == "localhost"
    assert host_name("[::1]:8765") == host_name("[::1]") == host_name("::1") == "::1"
    assert host_name("localhost:") == "localhost"
    for bad in (None, "", "localhost:80x", "[::1", "[::1]x", ":8765"):
        assert host_name(bad) is None, bad


def test_body_over_the_limit_is_413_by_length_and_chunked(dataset):
    with BackgroundServer(LabelServerConfig(dataset, annotator="alice", port=0)) as srv:
        port = _port(srv)
        js = {"Content-Type": "application/json"}
        assert _request(port, "POST", "/api/label", body=b" " * BIG, headers=js)[0] == 413
        chunks = (b" " * 65536 for _ in range(BIG // 65536 + 1))  # no Content-Length
        assert _request(port, "POST", "/api/label", body=chunks, chunked=True, headers=js)[0] == 413
        head = b"POST /api/label HTTP/1.1\r\nHost: localhost\r\nContent-Length: 5000000\r\n"
        reply = _raw(port, head + b"Connection: close\r\n\r\n")  # refused before the body
        assert reply.startswith(b"HTTP/1.1 413") and reply.endswith(b"Content Too Large")
        assert not (dataset / LABELS_FILE).exists()
        assert _request(port, "POST", "/api/label", body=json.dumps(LABEL), headers=js)[0] == 200


def test_body_limit_is_configurable(dataset):
    c = TestClient(create_app(LabelServerConfig(dataset, annotator="alice", max_body_bytes=1024)))
    body = {**LABEL, "annotator": "bob"}
    assert c.post("/api/label", json=body).status_code == 200
    padded = json.dumps(body) + " " * 1024
    r = c.post("/api/label", content=padded, headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    r = c.post("/api/label", content=iter([padded.encode()]))  # streamed
    assert r.status_code == 413 and r.request.headers["transfer-encoding"] == "chunked"
    assert c.get("/api/state", params={"annotator": "bob"}).json()["counts"] == {"bob": 1}


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"max_body_bytes": 10}, "max_body_bytes must be in 1024"),
        ({"max_body_bytes": True}, "max_body_bytes"),
        ({"allow_host": ("a b",)}, "allow_host 'a b' is not"),
        ({"allow_host": ("evil.example/x",)}, "evil.example/x"),
        ({"allow_host": "lab-pc"}, "a tuple of names, got 'lab-pc'"),
        ({"cmap": "nope"}, "unknown matplotlib colormap 'nope'; use e.g. plasma"),
        ({"cmap": "gray"}, "grey entries"),
    ],
)
def test_config_rejects_bad_guards(dataset, kwargs, message):
    with pytest.raises(UivnavError, match=message):
        LabelServerConfig(dataset, annotator="alice", **kwargs)


def test_suggested_colormaps_are_accepted(dataset):
    for cmap in SUGGESTED_CMAPS:
        assert LabelServerConfig(dataset, annotator="alice", cmap=cmap).cmap == cmap


def test_unknown_cmap_is_one_line_exit_2(dataset, capsys):
    assert main(["label", str(dataset), "--annotator", "alice", "--cmap", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'nope'" in err and "viridis" in err
    argv = ["label", str(dataset), "--annotator", "alice", "--allow-host", "a", "--allow-host"]
    assert main([*argv, "b c"]) == 2
    assert "allow_host 'b c'" in capsys.readouterr().err


# --- ir/ and its stamp -------------------------------------------------------------------


@pytest.fixture
def ir_dataset(make_dataset, tmp_path):
    """A dataset `uivnav ir` can read (frames.csv with the image size), its ir/ made by it."""
    ds = make_dataset(tmp_path / "ds", n=3, int_ids=True)
    _add_sizes(ds)
    assert main(["ir", "--dataset", str(ds)]) == 0
    return ds


def _add_sizes(ds):
    head, *rows = (ds / "frames.csv").read_text().splitlines()
    (ds / "frames.csv").write_text(
        "\n".join([f"{head},width,height"] + [f"{r},32,24" for r in rows]) + "\n"
    )


def _resume(ds, make_dataset, tmp_path, n):
    """The dataset grown to ``n`` frames, as a resumed `uivnav dataset` leaves it."""
    bigger = make_dataset(tmp_path / "bigger", n=n, int_ids=True)
    _add_sizes(bigger)
    for kind in ("rgb", "depth", "seg"):
        for i in range(n):
            name = f"{i:06d}.png"
            (ds / kind / name).write_bytes((bigger / kind / name).read_bytes())
    (ds / "frames.csv").write_text((bigger / "frames.csv").read_text())


def _state(ds):
    return TestClient(create_app(LabelServerConfig(ds, annotator="alice"))).get("/api/state")


def test_fresh_ir_is_served(ir_dataset):
    stamp = json.loads((ir_dataset / "ir" / IR_STAMP).read_text())
    assert stamp["frames"] == 3 and stamp["made_by"] == {
        "source": "ground-truth",
        "max_depth_m": 20.0,
        "cmap": "plasma",
    }
    (ir_dataset / "depth" / "000001.png").unlink()  # served from ir/, so not needed
    c = TestClient(create_app(LabelServerConfig(ir_dataset, annotator="alice")))
    assert c.get("/api/state").json()["total"] == 3
    png = c.get("/api/frames/1/ir.png")
    assert png.status_code == 200
    served = np.asarray(Image.open(io.BytesIO(png.content)))
    np.testing.assert_array_equal(served, np.asarray(Image.open(ir_dataset / "ir" / "000001.png")))


def test_ir_stamp_records_the_nets(ir_dataset):
    models = Path(uivnav.__file__).parent / "models"
    nets = {"depth": models / "depth.onnx", "seg": models / "seg_oyster.onnx"}
    argv = ["--depth-model", str(nets["depth"]), "--seg-model", str(nets["seg"])]
    assert main(["ir", "--dataset", str(ir_dataset), "--cmap", "viridis", *argv]) == 0
    made_by = json.loads((ir_dataset / "ir" / IR_STAMP).read_text())["made_by"]
    assert made_by["source"] == "onnx" and made_by["cmap"] == "viridis"
    for role, path in nets.items():
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert made_by["nets"][role] == {"file": str(path), "sha256": digest}
    assert made_by["specs"]["depth"]["mode"] == "metric"
    assert _state(ir_dataset).json()["total"] == 3


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda ir: (ir / IR_STAMP).unlink(), "has no stamp.json: not a finished `uivnav ir`"),
        (lambda ir: (ir / "000002.png").unlink(), "lacks 000002.png"),
        (lambda ir: (ir / IR_STAMP).write_text("{"), "cannot read"),
    ],
)
def test_unfinished_ir_is_refused(ir_dataset, capsys, damage, message):
    damage(ir_dataset / "ir")
    with pytest.raises(UivnavError, match=message):
        create_app(LabelServerConfig(ir_dataset, annotator="alice"))
    assert main(["label", str(ir_dataset), "--annotator", "alice", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "uivnav ir --dataset" in err


def test_ir_of_a_resumed_dataset_is_refused_until_ir_is_run_again(
    ir_dataset, make_dataset, tmp_path
):
    _resume(ir_dataset, make_dataset, tmp_path, 5)
    with pytest.raises(UivnavError, match="holds the IR of 3 frames, frames.csv has 5"):
        _state(ir_dataset)
    assert main(["ir", "--dataset", str(ir_dataset)]) == 0
    assert _state(ir_dataset).json()["total"] == 5
    assert json.loads((ir_dataset / "ir" / IR_STAMP).read_text())["frames"] == 5


def test_a_failed_ir_run_leaves_the_old_folder(ir_dataset, make_dataset, tmp_path, capsys):
    _resume(ir_dataset, make_dataset, tmp_path, 4)
    (ir_dataset / "depth" / "000003.png").write_bytes(b"\x89PNG broken")
    before = sorted(p.name for p in (ir_dataset / "ir").iterdir())
    assert main(["ir", "--dataset", str(ir_dataset)]) == 2
    assert "000003.png" in capsys.readouterr().err
    assert sorted(p.name for p in (ir_dataset / "ir").iterdir()) == before
    assert sorted(p.name for p in ir_dataset.iterdir() if p.name.startswith(".")) == []
    with pytest.raises(UivnavError, match="3 frames, frames.csv has 4"):
        _state(ir_dataset)
