import numpy as np
import pytest
import yaml
from PIL import Image

from uivnav.cli import main
from uivnav.errors import UivnavError
from uivnav.sim.world import OBSTACLE, OOI, SAND, SiteMap, StartPose, load_site, save_site


def test_round_trip_keeps_everything(tmp_path, half_ooi_site):
    half_ooi_site.relief[:] = np.linspace(0, 1.5, half_ooi_site.cols, dtype=np.float32)
    path = save_site(half_ooi_site, tmp_path)
    back = load_site(path)
    assert back.name == "half"
    np.testing.assert_array_equal(back.classes, half_ooi_site.classes)
    np.testing.assert_allclose(back.relief, half_ooi_site.relief, atol=6e-4)
    assert back.start == half_ooi_site.start
    assert back.resolution_m == 0.5


def test_cells_follow_the_world_frame(half_ooi_site):
    # row 0 is the north edge: y just below the top is row 0, y near 0 is the last row
    assert half_ooi_site.cell(0.1, 9.9) == (0, 0)
    assert half_ooi_site.cell(19.9, 0.1) == (19, 39)
    assert half_ooi_site.class_at(3.0, 7.0) == OOI
    assert half_ooi_site.class_at(3.0, 3.0) == SAND
    assert half_ooi_site.class_at(15.0, 2.0) == OBSTACLE
    assert half_ooi_site.surface_height(15.0, 2.0) == pytest.approx(8.0)


def _write(tmp_path, rgb, **overrides):
    Image.fromarray(rgb).save(tmp_path / "m.png")
    doc = {"name": "t", "class_map": "m.png", "resolution_m": 0.5}
    doc.update(overrides)
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "t.yaml"


def test_wrong_colour_names_first_pixel(tmp_path):
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[2, 5] = (0, 0, 255)
    rgb[4, 1] = (9, 9, 9)
    with pytest.raises(UivnavError, match=r"row 2, col 5.*\(0, 0, 255\)"):
        load_site(_write(tmp_path, rgb))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"resolution_m": 0}, "resolution_m must be positive"),
        ({"resolution_m": -1.0}, "resolution_m must be positive"),
        ({"class_map": "missing.png"}, "does not exist"),
        ({"start": {"x_m": 50.0, "y_m": 1.0}}, "outside the site"),
        ({"start": {"x_m": 1.2, "y_m": 1.2}}, "inside an obstacle"),
        ({"ooi": "coral"}, "ooi must be one of"),
    ],
)
def test_bad_site_maps_are_clear_errors(tmp_path, overrides, message):
    rgb = np.zeros((6, 8, 3), np.uint8)
    rgb[3:6, 0:4] = (255, 0, 0)  # obstacle in the south-west corner
    with pytest.raises(UivnavError, match=message):
        load_site(_write(tmp_path, rgb, **{"start": {"x_m": 3.0, "y_m": 2.9}, **overrides}))


def test_corrupt_png_and_bad_yaml(tmp_path):
    (tmp_path / "m.png").write_bytes(b"not a png")
    (tmp_path / "t.yaml").write_text("name: t\nclass_map: m.png\nresolution_m: 0.5\n")
    with pytest.raises(UivnavError, match="not a readable PNG"):
        load_site(tmp_path / "t.yaml")
    (tmp_path / "u.yaml").write_text("name: [unclosed\n")
    with pytest.raises(UivnavError, match="not valid YAML"):
        load_site(tmp_path / "u.yaml")


def test_start_above_surface_rejected():
    with pytest.raises(UivnavError, match="above the surface"):
        SiteMap(
            "s", np.zeros((4, 4), np.uint8), 1.0, water_depth_m=3.0, start=StartPose(1, 1, 0, 5)
        )


def test_cli_reports_unknown_scenario_in_one_line(capsys):
    assert main(["scenarios", "--show", "atlantis"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "unknown scenario 'atlantis'" in err[0]


def test_cli_lists_scenarios(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("grid_world", "e_shape", "disconnected_paths", "branching_corridor", "rock_reef"):
        assert name in out
