"""The CLI fuzzed in-process: numeric options with NaN, inf, negative and huge values, seeds,
broken frames.csv rows and whole mutated frames.csv files, garbage checkpoints. Every run ends in
a valid result (exit 0) or in exactly one ``error:`` line and exit 2, never a traceback."""

import contextlib
import io
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

from uivnav.cli import main
from uivnav.errors import SEED_MAX, UivnavError
from uivnav.io.frames import IMAGE_COLUMNS, append_frames, read_frames
from uivnav.io.labels import append_labels, make_label
from uivnav.io.layout import write_frame

MODELS = Path(__file__).parents[2] / "src" / "uivnav" / "models"
W, H = 32, 24
FLOATS = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e308, 1e-300, -0.0]),
    st.floats(allow_nan=True, allow_infinity=True),
)
INTS = st.one_of(  # one valid count, else negative, zero or huge
    st.sampled_from([1, 0, -1, 2**31, 2**63, -(2**63)]),
    st.integers(max_value=0),
    st.integers(min_value=10**6),
)


def fuzz(n: int):
    return settings(
        max_examples=n,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


def run_cli(args: list[str]) -> tuple[int, str, str]:
    """``uivnav ARGS`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(args)
        except SystemExit as exc:  # argparse's own usage errors
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def check(args: list[str]) -> str:
    """Run and assert: exit 0, or exit 2 with exactly one ``error:`` line (the last)."""
    rc, _, err = run_cli(args)
    assert "Traceback" not in err
    if rc == 0:
        _event("valid result")
        return "ok"
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if "error:" in line]
    assert rc == 2 and len(errors) == 1 and lines[-1] == errors[0], err
    _event("one-line error")
    return errors[0]


def _event(what: str) -> None:
    if currently_in_test_context():
        event(what)


def _frame_rows(n: int) -> list[dict]:
    return [
        {"frame_id": i, "world": f"w{i % 2}", "site_index": -1, "ooi": "oyster", "site_seed": 1,
         "seed": i, "width": W, "height": H, "max_range_m": 20.0, "pitch_deg": 0.0}
        for i in range(n)
    ]  # fmt: skip


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """Four 32×24 frames in the dataset format, labelled, written through uivnav.io."""
    root = tmp_path_factory.mktemp("cli") / "ds"
    rng = np.random.default_rng(0)
    for sub in ("rgb", "depth", "seg"):
        (root / sub).mkdir(parents=True)
    for i in range(4):
        seg = np.zeros((H, W), np.uint8)
        seg[:, : W // 2 if i % 2 else W] = 1
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        write_frame(root, i, rgb, rng.uniform(1, 15, (H, W)), seg)
    append_frames(root, _frame_rows(4))
    append_labels(
        root / "labels.csv", [make_label(str(i), 1 + i, 3, "expert", "expert") for i in range(4)]
    )
    return root


@pytest.fixture(scope="module")
def policy_pt(tmp_path_factory) -> Path:
    """An untrained policy checkpoint for this dataset's frame size."""
    from uivnav.policy.meta import PolicyConfig, PolicyMeta
    from uivnav.policy.model import PolicyNet, save_checkpoint

    meta = PolicyMeta(config=PolicyConfig(backbone="small_cnn", height=H, width=W))
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    return save_checkpoint(path, PolicyNet(meta.config), meta)


@fuzz(30)
@given(value=FLOATS)
def test_ir_max_depth(dataset, value):
    check(["ir", "--dataset", str(dataset), "--subdir", "ir_fuzz", f"--max-depth={value!r}"])


@fuzz(5)
@given(
    option=st.sampled_from(["--lr", "--val-fraction", "--lam", "--sigma", "--max-depth"]),
    value=FLOATS,
)
def test_train_policy_float_options(dataset, tmp_path, option, value):
    out = tmp_path / "tp"
    shutil.rmtree(out, ignore_errors=True)
    check(["train-policy", str(dataset), "--profile", "tiny", "--epochs", "1", "--out", str(out),
           f"{option}={value!r}"])  # fmt: skip


@fuzz(8)
@given(option=st.sampled_from(["--epochs", "--batch-size", "--threads"]), value=INTS)
def test_train_policy_int_options(dataset, tmp_path, option, value):
    out = tmp_path / "tpi"
    shutil.rmtree(out, ignore_errors=True)
    check(["train-policy", str(dataset), "--profile", "tiny", "--out", str(out),
           *(["--epochs", "1"] if option != "--epochs" else []), f"{option}={value}"])  # fmt: skip


@fuzz(40)
@given(
    w=FLOATS,
    h=st.one_of(st.just(10.0), FLOATS),
    option=st.sampled_from(["--width", "--height", "--frames", "--sites", "--tanks"]),
    value=st.one_of(st.just(8), INTS),
)
def test_dataset_sizes_fail_before_any_folder(tmp_path, w, h, option, value):
    out = tmp_path / "new"
    shutil.rmtree(out, ignore_errors=True)
    args = ["dataset", "--out", str(out), "--sites", "1", "--frames", "1", "--width", "8",
            "--height", "8", f"--site-size={w!r},{h!r}", option, str(value)]  # fmt: skip
    if check(args) != "ok":
        assert not out.exists()


@pytest.fixture(scope="module")
def small_site(tmp_path_factory) -> Path:
    """A 6 m × 4 m site: a lawnmower covers it in a few steps."""
    from uivnav.sim.world import OOI, SiteMap, StartPose, save_site

    classes = np.zeros((8, 12), np.uint8)
    classes[:4] = OOI
    site = SiteMap("small", classes, 0.5, start=StartPose(1.0, 1.0, 0.0, 3.0))
    return save_site(site, tmp_path_factory.mktemp("site"))


@fuzz(8)
@given(value=FLOATS)
def test_survey_budget(small_site, tmp_path, value):
    check(["survey", "--world", str(small_site), "--controller", "bcd", "--out",
           str(tmp_path / "s"), f"--budget-m={value!r}"])  # fmt: skip


SEEDS = st.one_of(  # the bounds of numpy's range and past them, mostly refused
    st.sampled_from([0, SEED_MAX, -1, SEED_MAX + 1, -(2**63)]),
    st.integers(max_value=-1),
    st.integers(min_value=SEED_MAX + 1),
)


@fuzz(16)
@given(command=st.sampled_from(["render", "survey", "sim-vehicle", "dataset"]), seed=SEEDS)
def test_seeds(small_site, tmp_path, command, seed):
    """A seed numpy refuses is one line with the range, before anything is written."""
    import uivnav.deploy.sim_vehicle as sim_vehicle

    out = tmp_path / "o"
    shutil.rmtree(out, ignore_errors=True)
    world = ["--world", str(small_site)]
    args = {
        "render": ["render", *world, "--frames", "1", "--width", "16", "--height", "12"],
        "survey": ["survey", *world, "--controller", "bcd", "--budget-m", "2"],
        "dataset": ["dataset", "--sites", "1", "--frames", "1", "--width", "8", "--height", "8",
                    "--no-progress"],
    }.get(command, ["sim-vehicle", "--site", str(small_site)])  # fmt: skip
    out_args = [] if command == "sim-vehicle" else ["--out", str(out)]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sim_vehicle, "serve", lambda cfg: {})  # its config is built, not served
        line = check([*args, *out_args, f"--seed={seed}"])
    if 0 <= seed <= SEED_MAX:
        assert line == "ok"
    else:
        assert line == f"error: seed must be an integer in 0..2**128-1, got {seed}"
        assert not out.exists()


@fuzz(12)
@given(option=st.sampled_from(["--origin-lat-deg", "--origin-lon-deg"]), value=FLOATS)
def test_sim_vehicle_origin(small_site, option, value):
    """A GPS origin off the globe (or NaN) is refused before the emulator starts."""
    import uivnav.deploy.sim_vehicle as sim_vehicle

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sim_vehicle, "serve", lambda cfg: {})
        line = check(["sim-vehicle", "--site", str(small_site), f"{option}={value!r}"])
    limit = 90 if option == "--origin-lat-deg" else 180
    assert (line == "ok") == (abs(value) <= limit), line


@fuzz(25)
@given(port=INTS, prefetch=st.one_of(st.just(8), INTS))
def test_label_server_options(dataset, port, prefetch):
    """The label server's options (it is built, not served)."""
    import uivnav.label.server as server

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(server, "serve", lambda cfg: server.create_app(cfg) and None)
        check(["label", str(dataset), f"--port={port}", f"--prefetch={prefetch}"])


# --- frames.csv through every command that reads it ------------------------------------------

CELL = st.one_of(
    st.sampled_from(["x1", "1.5", "", "-3", "../../outside/secret", "nan", "1e999", "wide", "0"]),
    st.text("0123456789.-e", max_size=5),
)
READERS = {
    "ir": lambda d, _: ["ir", "--dataset", str(d), "--subdir", "ir_fuzz"],
    "perception-eval": lambda d, _: [
        "perception-eval",
        "--data",
        str(d),
        "--depth-model",
        str(MODELS / "depth.onnx"),
        "--seg-model",
        str(MODELS / "seg_oyster.onnx"),
    ],  # fmt: skip
    "label": lambda d, _: ["label", str(d), "--port", "0"],
    "autolabel": lambda d, _: ["autolabel", str(d)],
    "train-policy": lambda d, t: [
        "train-policy",
        str(d),
        "--profile",
        "tiny",
        "--epochs",
        "1",
        "--out",
        str(t / "tp"),
    ],  # fmt: skip
}


@fuzz(24)
@given(
    command=st.sampled_from(sorted(READERS)),
    column=st.sampled_from(["frame_id", "width", "height", "seed", "max_range_m", "pitch_deg"]),
    row=st.integers(0, 3),
    value=CELL,
)
def test_broken_frames_csv(dataset, tmp_path, command, column, row, value):
    """A frames.csv row with a bad value: one line naming file, row and column, or a result."""
    import uivnav.label.server as server

    root = tmp_path / "d"
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(dataset, root)
    lines = (root / "frames.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row + 1].split(",")
    cells[header.index(column)] = value
    lines[row + 1] = ",".join(cells)
    (root / "frames.csv").write_text("\n".join(lines) + "\n")
    shutil.rmtree(tmp_path / "tp", ignore_errors=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(server, "serve", lambda cfg: server.create_app(cfg) and None)
        line = check(READERS[command](root, tmp_path))
    if line != "ok" and "frames.csv" in line:
        where = re.search(r"\brows? ([\d, and]+), column (\w+)", line)  # "rows 1 and 3, …"
        assert str(row + 1) in where.group(1).split() and where.group(2) == column, line


MUTATIONS = (
    "drop column", "repeat row", "respell id", "swap columns", "shuffle rows", "cut",
    "insert line", "header only",
)  # fmt: skip


def _mutated(text: str, mutation: str, column: int, row: int, cut: int, junk: str) -> str:
    """frames.csv ``text`` (a header, four rows) changed by ``mutation`` at ``column``/``row``."""
    lines = text.splitlines()
    cells = [line.split(",") for line in lines]
    column %= len(cells[0])
    if mutation == "drop column":
        cells = [c[:column] + c[column + 1 :] for c in cells]
    elif mutation == "repeat row":
        cells.insert(row + 2, list(cells[row + 1]))
    elif mutation == "respell id":  # "1" → "001": the same images, 000001.png
        cells[row + 1][0] = f"{int(cells[(row + 1) % 4 + 1][0]):03d}"
    elif mutation == "swap columns":
        for c in cells[1:]:
            c[column], c[-1] = c[-1], c[column]
    elif mutation == "shuffle rows":
        cells[1:] = cells[1:][row:] + cells[1:][:row][::-1]
    elif mutation == "insert line":
        cells.insert(row + 1, [junk])
    elif mutation == "header only":
        cells = cells[:1]
    out = "\n".join(",".join(c) for c in cells) + "\n"
    return out[: cut % (len(out) + 1)] if mutation == "cut" else out


@fuzz(30)
@given(
    command=st.sampled_from(["ir", "perception-eval"]),
    mutation=st.sampled_from(MUTATIONS),
    column=st.integers(0, 40),
    row=st.integers(0, 3),
    cut=st.integers(0, 10**4),
    junk=st.text(max_size=20),
)
def test_mutated_frames_csv(dataset, tmp_path, command, mutation, column, row, cut, junk):
    """A whole frames.csv mutated: its reader's one-line error, word for word, or a result with
    one IR image a row."""
    root = tmp_path / "m"
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(dataset, root)
    text = (root / "frames.csv").read_text()
    (root / "frames.csv").write_text(_mutated(text, mutation, column, row, cut, junk))
    try:
        frames = read_frames(root, integer_ids=True, need=IMAGE_COLUMNS)  # as ir and eval read it
    except UivnavError as exc:
        assert check(READERS[command](root, tmp_path)) == f"error: {exc}"
        header = text.split("\n")[0].split(",")
        dropped = header[column % len(header)]
        if mutation == "drop column" and dropped in ("frame_id", *IMAGE_COLUMNS):
            assert f"has no {dropped} column" in str(exc)
        if mutation in ("repeat row", "respell id"):
            assert "column frame_id" in str(exc) and "is listed twice" in str(exc)
        return
    if check(READERS[command](root, tmp_path)) == "ok" and command == "ir":
        assert len(list((root / "ir_fuzz").glob("*.png"))) == len(frames) > 0


# --- checkpoints -----------------------------------------------------------------------------


def _garbage(kind: str, good: bytes, cut: int, raw: bytes) -> bytes:
    if kind == "truncated":
        return good[: cut % max(len(good), 1)]
    if kind == "flipped":
        data = bytearray(good)
        data[cut % len(data)] ^= 0xFF
        return bytes(data)
    return raw


@fuzz(15)
@given(
    kind=st.sampled_from(["truncated", "flipped", "random", "numpy-pickle", "other-dict"]),
    cut=st.integers(0, 2**20),
    raw=st.binary(max_size=64),
)
def test_garbage_init_checkpoint(dataset, policy_pt, tmp_path, kind, cut, raw):
    import torch

    bad = tmp_path / "bad.pt"
    if kind == "numpy-pickle":
        torch.save({"state_dict": np.zeros(3), "meta": {}}, bad)
    elif kind == "other-dict":
        torch.save({"state_dict": {}, "meta": {"kind": "depth"}}, bad)
    else:
        bad.write_bytes(_garbage(kind, policy_pt.read_bytes(), cut, raw))
    out = tmp_path / "ft"
    shutil.rmtree(out, ignore_errors=True)
    check(["train-policy", str(dataset), "--profile", "tiny", "--epochs", "1", "--out", str(out),
           "--init", str(bad)])  # fmt: skip


@fuzz(10)
@given(
    kind=st.sampled_from(["truncated", "flipped", "random"]),
    which=st.sampled_from(["policy", "depth"]),
    cut=st.integers(0, 2**22),
    raw=st.binary(max_size=64),
)
def test_garbage_onnx_models(small_site, tmp_path, kind, which, cut, raw):
    """A garbage policy or depth .onnx in a models folder: survey with uivnav fails in one line."""
    models = tmp_path / "models"
    shutil.rmtree(models, ignore_errors=True)
    models.mkdir()
    name = {"policy": "policy.onnx", "depth": "depth.onnx"}[which]
    for f in ("policy.onnx", "depth.onnx", "seg_oyster.onnx"):
        if f != name:
            (models / f).symlink_to(MODELS / f)
    (models / name).write_bytes(_garbage(kind, (MODELS / name).read_bytes(), cut, raw))
    oyster = {"depth": "depth.onnx", "seg": "seg_oyster.onnx"}
    manifest = {"policy": "policy.onnx", "perception": {"oyster": oyster}}
    (models / "manifest.json").write_text(json.dumps(manifest))
    check(["survey", "--world", str(small_site), "--controller", "uivnav", "--budget-m", "3",
           "--models-dir", str(models), "--out", str(tmp_path / "s")])  # fmt: skip


def test_closed_stdout_is_no_traceback(dataset):
    """``uivnav labels stats DS | head``: the reader leaves; no BrokenPipe traceback."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from uivnav.cli import main; sys.exit(main())",
         "labels", "stats", str(dataset)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    proc.stdout.close()  # before the child (still importing) writes a byte
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1 and err == ""


def _site_yaml(folder: Path, extra: str) -> Path:
    from PIL import Image

    Image.fromarray(np.zeros((40, 60, 3), np.uint8)).save(folder / "m.png")
    text = "name: s\nclass_map: m.png\nresolution_m: 0.2\nstart: {x_m: 2, y_m: 2}\n" + extra
    (folder / "s.yaml").write_text(text)
    return folder / "s.yaml"


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        ("start: {x_m: 2, y_m: 2, heading_deg: .nan}", r"start heading_deg must be a finite"),
        ("obstacle_height_m: .nan", r"obstacle_height_m must be a finite number, got nan"),
        ("water_depth_m: .nan", r"water_depth_m must be a finite number, got nan"),
        ("resolution_m: 1e-1", "ok"),  # YAML 1.1 reads 1e-1 as a string: taken as 0.1
    ],
)
def test_issue_site_maps(tmp_path, extra, expect):
    text = _site_yaml(tmp_path, "").read_text()
    if extra.startswith("start") or extra.startswith("resolution"):
        text = "\n".join(x for x in text.splitlines() if not x.startswith(extra.split(":")[0]))
    (tmp_path / "s.yaml").write_text(text + "\n" + extra + "\n")
    line = check(["survey", "--world", str(tmp_path / "s.yaml"), "--controller", "bcd",
                  "--budget-m", "5", "--out", str(tmp_path / "o")])  # fmt: skip
    assert line == "ok" if expect == "ok" else re.search(expect, line), line


def test_issue_cli_cases(dataset, policy_pt, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    text = (bad / "frames.csv").read_text()
    (bad / "frames.csv").write_text(text.replace("\n1,", "\nx1,", 1))
    assert "row 2, column frame_id: 'x1' is not an integer" in check(["ir", "--dataset", str(bad)])
    torch_pickle = tmp_path / "wrong.pt"
    import torch

    torch.save({"state_dict": np.zeros(2), "meta": {}}, torch_pickle)
    line = check(["train-policy", str(dataset), "--profile", "tiny", "--init", str(torch_pickle),
                  "--out", str(tmp_path / "ft")])  # fmt: skip
    assert "is not a policy checkpoint (torch cannot load it safely)" in line
    assert "must be a positive number of metres, got 0.0" in check(
        ["ir", "--dataset", str(dataset), "--max-depth", "0"]
    )
    out = tmp_path / "never"
    assert "site_size_m must be 8..400 m" in check(["dataset", "--out", str(out),
                                                    "--site-size", "1,1"])  # fmt: skip
    assert not out.exists()
