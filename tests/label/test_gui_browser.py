"""The labelling GUI in a real browser: headless Chromium driven by Selenium (Debian packages)."""

import shutil
import tempfile
from pathlib import Path

import pytest

from uivnav.label.labels import LABELS_FILE, label_table, read_labels
from uivnav.label.server import HEADLESS_CHROMIUM_FLAGS, BackgroundServer, LabelServerConfig

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not (Path(CHROMIUM).is_file() and Path(CHROMEDRIVER).is_file()),
        reason="needs Debian's chromium and chromium-driver (apt-get install chromium "
        "chromium-driver)",
    ),
]


@pytest.fixture
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="uivnav-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        *HEADLESS_CHROMIUM_FLAGS,
        "--window-size=1280,820",
        f"--user-data-dir={profile}",
    ):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _js(driver, expr):
    return driver.execute_script(f"return {expr};")


def _wait(driver, expr, timeout=10.0):
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout, poll_frequency=0.05).until(lambda d: _js(d, expr))


def _wait_loaded(driver):
    _wait(driver, "window.uivnav && window.uivnav.ready && window.uivnav.pending === 0")
    _wait_shown(driver)


def _wait_shown(driver, idx=None):
    """Until frame ``idx`` (default: the current one) is drawn and every request answered."""
    i = "window.uivnav.idx" if idx is None else str(idx)
    _wait(driver, f"window.uivnav.idx === {i} && window.uivnav.drawn === {i}")
    _wait(driver, "window.uivnav.pending === 0")


def _press(driver, *keys, shift=False):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    chain = ActionChains(driver)
    if shift:
        chain.key_down(Keys.SHIFT)
    for k in keys:
        chain.send_keys(getattr(Keys, k) if k.isupper() and len(k) > 1 else k)
    if shift:
        chain.key_up(Keys.SHIFT)
    chain.perform()


def test_label_three_frames_by_keyboard_undo_and_reload(browser, dataset):
    with BackgroundServer(LabelServerConfig(dataset, annotator="alice", port=0)) as srv:
        browser.get(srv.url)
        _wait_loaded(browser)
        assert _js(browser, "window.uivnav.idx") == 0
        assert len(browser.find_elements("css selector", "#yaw-buttons button")) == 7
        assert len(browser.find_elements("css selector", "#pitch-buttons button")) == 7

        _press(browser, "2")  # yaw 10° L = class 5
        _press(browser, "2", shift=True)  # pitch 10° up = class 1
        _press(browser, "ENTER")
        _wait_shown(browser, 1)
        _press(browser, "ARROW_RIGHT", "ARROW_RIGHT")  # yaw 3 → 1 (10° R)
        _press(browser, "ENTER")
        _wait_shown(browser, 2)
        _press(browser, "7", "ARROW_DOWN")  # yaw 15° R = class 0, pitch 5° down = class 4
        _press(browser, "ENTER")
        _wait_shown(browser, 3)
        _press(browser, "BACKSPACE")  # undo the third label: back to frame 2
        _wait_shown(browser, 2)
        assert _js(browser, "[window.uivnav.yaw, window.uivnav.pitch]") == [0, 4]
        assert "alice 2 / 5" in browser.find_element("id", "progress-text").text
        timings = _js(browser, "window.uivnav.timings")
        print(f"frame shown after confirm (ms): {[round(t, 1) for t in timings]}")
        assert len(timings) == 3

        browser.refresh()
        _wait_loaded(browser)
        assert _js(browser, "window.uivnav.idx") == 2  # resumes at the first unlabelled frame
        assert _js(browser, "Object.keys(window.uivnav.labels).sort()") == ["s0_f000", "s0_f001"]
        assert "alice 2 / 5" in browser.find_element("id", "progress-text").text

    rows = read_labels(dataset / LABELS_FILE)
    assert rows.problems == []
    assert [(r.frame_id, r.yaw_class, r.pitch_class, r.source, r.annotator) for r in rows.rows] == [
        ("s0_f000", 5, 1, "human", "alice"),
        ("s0_f001", 1, 3, "human", "alice"),
        ("s0_f002", 0, 4, "human", "alice"),
        ("s0_f002", None, None, "undo", "alice"),
    ]
    live = label_table(dataset)
    assert live[["frame_id", "yaw_class", "pitch_class"]].values.tolist() == [
        ["s0_f000", 5, 1],
        ["s0_f001", 1, 3],
    ]


def test_corrupt_frame_is_skipped_and_reported(browser, tmp_path, make_dataset):
    ds = make_dataset(tmp_path / "ds", n=4, corrupt=[1])
    with BackgroundServer(LabelServerConfig(ds, annotator="bob", port=0)) as srv:
        browser.get(srv.url)
        _wait_loaded(browser)
        _press(browser, "ENTER")  # frame 0 saved; frame 1 is corrupt, so frame 2 shows
        _wait_shown(browser, 2)
        assert "s0_f001" in browser.find_element("id", "problems").text
    assert [r.frame_id for r in read_labels(ds / LABELS_FILE).rows] == ["s0_f000"]
