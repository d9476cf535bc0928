"""The report's per-site section against the targets, on a hand-made summary."""

from uivnav.evaluate.report import _uivnav_section


def _method(fraction, collisions=0.0, lost=0, runs=5, imaged=0.5):
    return {"ooi_fraction": fraction, "collisions": collisions, "runs": runs,
            "terminations": {"lost": lost}, "ooi_imaged_share": imaged}  # fmt: skip


def _summary():
    reef = {"bcd": _method(0.3), "bb": _method(0.6), "uivnav": _method(0.9, lost=2),
            "uivnav-gt-ir": _method(0.95), "expert": _method(0.97)}  # fmt: skip
    rock = {"bcd": _method(0.1), "uivnav": _method(0.12, collisions=0.2)}
    tank = {"bcd": _method(0.2), "uivnav": _method(0.1, collisions=1.0)}
    return {
        "sites": {
            "reef": {"ooi": "oyster", "oyster_site": True, "methods": reef},
            "rocks": {"ooi": "rock", "oyster_site": False, "methods": rock},
            "tank": {"ooi": "oyster", "oyster_site": False, "methods": tank},
            "no_uivnav": {"ooi": "oyster", "oyster_site": True, "methods": {"bcd": _method(0.2)}},
        },
    }


def test_targets_are_marked_per_site_kind_and_gaps_are_shown():
    rows = {line.split(" | ")[0][2:]: line for line in _uivnav_section(_summary()) if "|" in line}
    reef = rows["reef"]
    assert "3.00× ✓ (≥ 1.5×)" in reef
    assert "1.50× ✗ (≥ 2×), unreachable: 2 × 0.600 > 1" in reef
    assert (
        "| 0/5 | 2/5 | 0.500 | 0.950 | 0.970 |" in reef
    )  # collisions, lost, imaged, gt-ir, expert
    assert "1.20× ✗ (≥ 1.36×)" in rows["rocks"] and "1/5 ✗" in rows["rocks"]
    assert "| 0.50× | – | 5/5 |" in rows["tank"]  # neither headline nor rock: no target marks
    assert "no_uivnav" not in rows


def test_no_uivnav_no_section():
    summary = _summary()
    summary["sites"] = {"no_uivnav": summary["sites"]["no_uivnav"]}
    assert _uivnav_section(summary) == []


def test_a_method_whose_every_run_collided_shows_no_fraction():
    summary = _summary()
    summary["sites"]["tank"]["methods"]["uivnav"]["ooi_fraction"] = None  # all runs collided
    rows = {line.split(" | ")[0][2:]: line for line in _uivnav_section(summary) if "|" in line}
    assert rows["tank"].startswith("| tank | – | – | – | 5/5 |")
