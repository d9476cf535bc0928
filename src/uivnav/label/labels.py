"""Label agreement and statistics of a dataset's ``labels.csv``.

Reading and writing the file (append-only, crash-safe, the labels in force) is
:mod:`uivnav.io.labels`'s; its names are re-exported here for the labelling stage.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uivnav.actions import CENTER_CLASS, N_CLASSES
from uivnav.errors import UivnavError
from uivnav.io.labels import (
    COLUMNS,
    EXPERT_ANNOTATOR,
    LABELS_FILE,
    SOURCES,
    UNDO,
    LabelFile,
    LabelRow,
    LabelStore,
    append_labels,
    by_annotator,
    check_annotator,
    check_class,
    label_table,
    live_labels,
    make_label,
    make_retraction,
    now_iso,
    parse_labels,
    read_labels,
)

__all__ = [
    "COLUMNS",
    "EXPERT_ANNOTATOR",
    "LABELS_FILE",
    "SOURCES",
    "UNDO",
    "LabelFile",
    "LabelRow",
    "LabelStore",
    "agreement",
    "append_labels",
    "by_annotator",
    "check_annotator",
    "check_class",
    "cohen_kappa",
    "format_stats",
    "label_table",
    "labels_stats",
    "live_labels",
    "make_label",
    "make_retraction",
    "now_iso",
    "parse_labels",
    "read_labels",
]


# --- agreement --------------------------------------------------------------------------------


def cohen_kappa(a: np.ndarray, b: np.ndarray, n_classes: int = N_CLASSES) -> float:
    """Cohen's κ of two label vectors; 1.0 when both raters use one and the same class only."""
    a, b = np.asarray(a, int), np.asarray(b, int)
    if a.size == 0:
        return float("nan")
    po = float(np.mean(a == b))
    pa = np.bincount(a, minlength=n_classes) / a.size
    pb = np.bincount(b, minlength=n_classes) / b.size
    pe = float(np.dot(pa, pb))
    return 1.0 if pe >= 1.0 else (po - pe) / (1.0 - pe)


def agreement(first: dict[str, LabelRow], second: dict[str, LabelRow]) -> dict:
    """Agreement of two annotators' labels on the frames both labelled."""
    common = sorted(set(first) & set(second))
    out: dict = {"frames": len(common)}
    if not common:
        return out
    ya = np.array([first[f].yaw_class for f in common])
    yb = np.array([second[f].yaw_class for f in common])
    pa = np.array([first[f].pitch_class for f in common])
    pb = np.array([second[f].pitch_class for f in common])
    yaw_d, pitch_d = np.abs(ya - yb), np.abs(pa - pb)
    out.update(
        yaw_exact=float(np.mean(yaw_d == 0)),
        pitch_exact=float(np.mean(pitch_d == 0)),
        both_exact=float(np.mean((yaw_d == 0) & (pitch_d == 0))),
        yaw_within1=float(np.mean(yaw_d <= 1)),
        pitch_within1=float(np.mean(pitch_d <= 1)),
        both_within1=float(np.mean((yaw_d <= 1) & (pitch_d <= 1))),
        yaw_kappa=cohen_kappa(ya, yb),
        pitch_kappa=cohen_kappa(pa, pb),
    )
    return out


def labels_stats(root: str | Path, annotators: Sequence[str] | None = None) -> dict:
    """Counts per annotator, class histograms, file problems and pairwise agreement."""
    root = Path(root)
    if not root.is_dir():
        raise UivnavError(f"dataset folder {str(root)!r} does not exist")
    path = root / LABELS_FILE
    if not path.is_file():
        raise UivnavError(f"dataset {str(root)!r} has no {LABELS_FILE} yet")
    lf = read_labels(path)
    live = by_annotator(lf.rows)
    names = sorted(live)
    if annotators:
        unknown = [a for a in annotators if a not in live]
        if unknown:
            raise UivnavError(
                f"annotator(s) {', '.join(unknown)} have no labels in {str(path)!r}; "
                f"annotators there: {', '.join(names) or 'none'}"
            )
        names = list(annotators)
    per = {}
    for name in names:
        rows = live[name].values()
        per[name] = {
            "labelled": len(live[name]),
            "sources": sorted({r.source for r in rows}),
            "yaw_hist": np.bincount([r.yaw_class for r in rows], minlength=N_CLASSES).tolist(),
            "pitch_hist": np.bincount([r.pitch_class for r in rows], minlength=N_CLASSES).tolist(),
            "straight_share": float(np.mean([r.yaw_class == CENTER_CLASS for r in rows])),
        }
    pairs = [
        {"a": a, "b": b, **agreement(live[a], live[b])}
        for i, a in enumerate(names)
        for b in names[i + 1 :]
    ]
    return {
        "file": str(path),
        "rows": len(lf.rows),
        "retractions": sum(r.is_retraction for r in lf.rows),
        "problems": lf.problems,
        "annotators": per,
        "agreement": pairs,
    }


def format_stats(stats: dict) -> str:
    """A plain-text report of :func:`labels_stats`."""
    lines = [
        f"{stats['file']}: {stats['rows']} rows ({stats['retractions']} undo), "
        f"{len(stats['problems'])} unreadable line(s)"
    ]
    lines += [f"  ! {p}" for p in stats["problems"][:20]]
    if len(stats["problems"]) > 20:
        lines.append(f"  ! … {len(stats['problems']) - 20} more")
    lines.append(f"{'annotator':<20} {'labelled':>8}  yaw histogram (0..6)      pitch histogram")
    for name, s in stats["annotators"].items():
        lines.append(
            f"{name:<20} {s['labelled']:>8}  {' '.join(f'{v:>3}' for v in s['yaw_hist'])}  "
            f"{' '.join(f'{v:>3}' for v in s['pitch_hist'])}"
        )
    for p in stats["agreement"]:
        if not p["frames"]:
            lines.append(f"{p['a']} vs {p['b']}: no frames labelled by both")
            continue
        lines.append(
            f"{p['a']} vs {p['b']} on {p['frames']} frames: exact yaw {p['yaw_exact']:.1%} "
            f"pitch {p['pitch_exact']:.1%} both {p['both_exact']:.1%}; within ±1 yaw "
            f"{p['yaw_within1']:.1%} pitch {p['pitch_within1']:.1%} both {p['both_within1']:.1%}; "
            f"Cohen's kappa yaw {p['yaw_kappa']:.3f} pitch {p['pitch_kappa']:.3f}"
        )
    return "\n".join(lines)
