"""Site-map files: NaN/inf refused in one line, YAML 1.1 number strings read, fuzzed files."""

import math

import numpy as np
import pytest
import yaml
from fuzzcheck import outcome
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from uivnav.errors import UivnavError
from uivnav.io.sitemap import SiteRecord, read_site_map, write_site_map
from uivnav.sim.world import SiteMap, StartPose, load_site

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SCALARS = ("resolution_m", "obstacle_height_m", "water_depth_m")
START = ("x_m", "y_m", "heading_deg", "altitude_m")


def _site_files(folder, doc_text: str | None = None, **fields):
    Image.fromarray(np.zeros((40, 40, 3), np.uint8)).save(folder / "m.png")
    doc = {"name": "t", "class_map": "m.png", "resolution_m": 0.5, **fields}
    (folder / "t.yaml").write_text(doc_text or yaml.safe_dump(doc))
    return folder / "t.yaml"


@pytest.mark.parametrize(
    "text",
    [
        "start: {x_m: 1, y_m: 1, heading_deg: .nan}",
        "obstacle_height_m: .nan",
        "water_depth_m: .nan",
        "water_depth_m: .inf",
        "resolution_m: .nan",
        "start: {x_m: .inf, y_m: 1}",
        "start: {x_m: 1, y_m: 1, altitude_m: -.inf}",
        "obstacle_height_m: nan",
    ],
)
def test_nan_and_inf_are_one_line_errors(tmp_path, text):
    base = "name: t\nclass_map: m.png\n" + ("" if "resolution_m" in text else "resolution_m: 0.5\n")
    path = _site_files(tmp_path, base + text + "\n")
    with pytest.raises(UivnavError, match="finite") as info:
        load_site(path)
    assert "\n" not in str(info.value)


def test_yaml11_number_strings_are_numbers(tmp_path):
    path = _site_files(
        tmp_path, "name: t\nclass_map: m.png\nresolution_m: 1e-1\nwater_depth_m: 2e1\n"
    )
    site = load_site(path)
    assert site.resolution_m == pytest.approx(0.1) and site.water_depth_m == 20.0
    with pytest.raises(UivnavError, match="must be a number, got 'fast'"):
        load_site(_site_files(tmp_path, "name: t\nclass_map: m.png\nresolution_m: fast\n"))
    with pytest.raises(UivnavError, match="must be a number, got True"):
        load_site(_site_files(tmp_path, resolution_m=True))


def test_sitemap_rejects_non_finite_values():
    classes = np.zeros((4, 4), np.uint8)
    relief = np.zeros((4, 4), np.float32)
    relief[1, 1] = np.nan
    with pytest.raises(UivnavError, match="NaN"):
        SiteMap("s", classes, 1.0, relief=relief)
    with pytest.raises(UivnavError, match="heading_deg must be finite"):
        SiteMap("s", classes, 1.0, start=StartPose(1, 1, math.nan, 2))
    for key in SCALARS:
        with pytest.raises(UivnavError, match=f"{key} must be positive"):
            SiteMap("s", classes, **{"resolution_m": 1.0, key: math.nan})


def test_record_round_trip(tmp_path):
    classes = np.zeros((5, 6), np.uint8)
    classes[0, :] = 1
    classes[4, 5] = 2
    relief = np.linspace(0, 1.5, 30, dtype=np.float32).reshape(5, 6)
    rec = SiteRecord("r", classes, 0.25, "rock", 3.0, 9.0, (0.5, 0.5, 45.0, 2.0), relief)
    back = read_site_map(write_site_map(rec, tmp_path))
    np.testing.assert_array_equal(back.classes, classes)
    np.testing.assert_allclose(back.relief, relief, atol=1e-3)
    assert (back.name, back.resolution_m, back.ooi, back.start) == ("r", 0.25, "rock", rec.start)


# --- fuzz ------------------------------------------------------------------------------------

NUMBERS = st.one_of(
    st.floats(0.5, 3.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**30), 10**30),
    st.sampled_from(["1e-1", "2E1", "nan", "-inf", "0x10", "abc", "", "1_000"]),
    st.booleans(),
    st.none(),
    st.lists(st.integers(), max_size=2),
)
COLOURS = [(0, 0, 0)] * 4 + [(0, 255, 0), (255, 0, 0), (0, 0, 255), (1, 2, 3)]


@FUZZ
@given(
    scalars=st.dictionaries(st.sampled_from(SCALARS), NUMBERS, max_size=2),
    start=st.one_of(
        st.none(), st.none(), st.dictionaries(st.sampled_from(START), NUMBERS), st.integers()
    ),
    ooi=st.sampled_from(["oyster", "oyster", "rock", "coral", 7]),
    shape=st.tuples(st.integers(1, 12), st.integers(1, 12)).map(lambda s: (s[0] + 4, s[1] + 4)),
    colours=st.lists(st.sampled_from(COLOURS), min_size=1, max_size=2),
    mode=st.sampled_from(["RGB", "RGBA", "L", "P", "I;16"]),
    height=st.one_of(st.none(), st.sampled_from(["ok", "wrong_shape", "8bit", "garbage"])),
    seed=st.integers(0, 1000),
)
def test_fuzzed_site_maps_load_or_fail_in_one_line(
    tmp_path_factory, scalars, start, ooi, shape, colours, mode, height, seed
):
    """Any field values, class-map colours and modes, height maps: a valid site or one line."""
    folder = tmp_path_factory.mktemp("site")
    rng = np.random.default_rng(seed)
    rgb = np.array(colours, np.uint8)[rng.integers(0, len(colours), shape)]
    img = Image.fromarray(rgb)
    (img.convert(mode) if mode != "I;16" else Image.fromarray(rgb[..., 1].astype(np.uint16))).save(
        folder / "m.png"
    )
    doc = {"name": "f", "class_map": "m.png", "resolution_m": 0.5, "ooi": ooi, **scalars}
    if start is not None:
        doc["start"] = start
    if height == "garbage":
        (folder / "h.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    elif height:
        hshape = shape if height != "wrong_shape" else (shape[0] + 1, shape[1])
        arr = rng.integers(0, 3000, hshape).astype(np.uint16 if height != "8bit" else np.uint8)
        Image.fromarray(arr).save(folder / "h.png")
    if height:
        doc["height_map"] = "h.png"
    path = folder / "f.yaml"
    path.write_text(yaml.safe_dump(doc))
    site = outcome(load_site, path)
    if site is None:
        return
    values = [site.resolution_m, site.obstacle_height_m, site.water_depth_m]
    assert all(math.isfinite(v) and v > 0 for v in values)
    assert all(math.isfinite(v) for v in (site.start.x_m, site.start.y_m, site.start.heading_deg))
    assert site.inside(site.start.x_m, site.start.y_m) and np.isfinite(site.relief).all()


@FUZZ
@given(text=st.text(max_size=200), raw=st.binary(max_size=64), use_raw=st.booleans())
def test_fuzzed_yaml_text_loads_or_fails_in_one_line(tmp_path_factory, text, raw, use_raw):
    folder = tmp_path_factory.mktemp("yaml")
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(folder / "m.png")
    path = folder / "s.yaml"
    prefix = b"name: s\nclass_map: m.png\nresolution_m: 0.5\n"
    path.write_bytes(prefix + (raw if use_raw else text.encode("utf-8", "replace")))
    outcome(load_site, path)
