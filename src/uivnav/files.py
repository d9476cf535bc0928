"""Crash-safe file writes shared by every stage.

Whole files are written to a temporary file beside and renamed over the target, so a reader sees
the old file or the new one, never half of one. Append-only tables (frames.csv, labels.csv) are
appended under an exclusive ``flock`` in one ``write`` and ``fsync``\\ ed, so a crash can at worst
leave the last line torn. Whole folders (a dataset, a benchmark's results) are built in a
temporary folder beside and renamed into place the same way.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image

from uivnav.errors import UivnavError


def save_png(img: np.ndarray, path: str | Path) -> Path:
    """Write ``img`` (uint8 H×W×3 / H×W, or uint16 H×W) as a PNG atomically.

    What the pixels of a dataset's images mean is :mod:`uivnav.io.images`'s business."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        Image.fromarray(img).save(tmp, format="PNG")
        os.replace(tmp, path)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror or exc})") from None
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file beside, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


@contextmanager
def atomic_folder(path: str | Path, replace: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``path`` to build it in; move it into place on success.

    A reader sees the old folder (or none) or the finished one, never half of one. On an
    exception the temporary folder is removed and ``path`` is left as it was. An existing
    ``path`` must be an empty folder, unless ``replace``: then the old folder is moved aside and
    removed once the new one is in place.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
        tmp.chmod(0o755)  # mkdtemp makes it private; the result is an ordinary folder
    except OSError as exc:
        msg = f"cannot write the output folder {str(path)!r} ({exc.strerror})"
        raise UivnavError(msg) from None
    old = None
    try:
        yield tmp
        if path.exists() and replace:
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            os.replace(path, old / path.name)
        elif path.exists():
            path.rmdir()
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def append_locked(
    path: str | Path, encode: Callable[[bytes], bytes], drop_torn: bool = False
) -> os.stat_result:
    """Append ``encode(first_line)`` to ``path`` under an exclusive lock, fsync'd.

    ``encode`` gets the file's first line (its header; ``b""`` for a new or empty file) and
    returns the bytes to append. A torn last line (no line end, from a crash) is ended with a
    newline first, or cut off when ``drop_torn``. Returns the file's stat after writing.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        size = os.fstat(fd).st_size
        first, prefix = b"", b""
        if size:
            with open(path, "rb") as f:
                first = f.readline().rstrip(b"\r\n")
                f.seek(size - 1)
                torn = f.read(1) != b"\n"
            if torn and drop_torn:
                with open(path, "rb") as f:
                    data = f.read()
                os.ftruncate(fd, data.rfind(b"\n") + 1)
                if data.rfind(b"\n") < 0:
                    first = b""
            elif torn:
                prefix = b"\n"
        payload = prefix + encode(first)
        written = 0
        while written < len(payload):
            written += os.write(fd, payload[written:])
        os.fsync(fd)
        return os.fstat(fd)
    except OSError as exc:
        raise UivnavError(f"cannot write {str(path)!r} ({exc.strerror})") from None
    finally:
        os.close(fd)  # closing releases the lock
