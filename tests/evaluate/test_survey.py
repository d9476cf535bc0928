import json

import numpy as np
import pytest
from PIL import Image

from uivnav.cli import main
from uivnav.evaluate.survey import SurveyConfig, survey
from uivnav.sim.world import OOI, SiteMap, StartPose, save_site


@pytest.fixture
def world(tmp_path):
    classes = np.zeros((60, 80), np.uint8)
    classes[20:40, :] = OOI
    site = SiteMap("strip", classes, 0.25, start=StartPose(2.0, 7.5, 0.0, 3.0))
    return save_site(site, tmp_path / "world")


def test_survey_writes_map_metrics_and_video(tmp_path, world):
    out = tmp_path / "survey"
    metrics = survey(
        SurveyConfig(
            world=str(world),
            controller="random",
            out=str(out),
            budget_m=4.0,
            video=str(out / "s.gif"),
            progress=False,
        )  # fmt: skip
    )
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["path_length_m"] == pytest.approx(metrics["path_length_m"])
    assert saved["controller"] == "random" and saved["site"] == "strip"
    assert 3.9 <= metrics["path_length_m"] <= 5.0
    assert Image.open(out / "trajectory.png").size[0] > 50
    gif = Image.open(out / "s.gif")
    assert gif.n_frames == metrics["steps"] + 1 or gif.n_frames == metrics["steps"]
    assert gif.size[0] > 3 * gif.size[1] - 40  # camera | IR | map side by side


def test_same_seed_same_survey(tmp_path, world):
    runs = [
        survey(
            SurveyConfig(
                world=str(world),
                controller="random",
                out=str(tmp_path / f"r{i}"),
                budget_m=6.0,
                seed=3,
                progress=False,
            )
        )  # fmt: skip
        for i in range(2)
    ]
    assert runs[0] == runs[1]


def test_bad_survey_input_is_one_line(tmp_path, world, capsys):
    assert main(["survey", "--world", str(world), "--controller", "nope"]) == 2
    assert "unknown controller 'nope'" in capsys.readouterr().err
    rc = main(["survey", "--world", str(world), "--video", str(tmp_path / "v.avi")])
    assert rc == 2
    assert "video must end in" in capsys.readouterr().err
