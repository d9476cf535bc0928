"""The diver's labelling GUI: a FastAPI app serving one static page and a small JSON API.

``uivnav label DATASET_DIR`` runs it on 127.0.0.1. The page (``static/``) shows a frame's IR
large (RGB beside it on a toggle), the seven yaw and seven pitch classes as buttons, and takes
keyboard shortcuts (listed on the page). Every confirmed label is POSTed and appended to
``labels.csv`` at once (see :mod:`uivnav.label.labels`); undo appends a retraction. Frames are
served by index as PNGs; the page prefetches the next ones so a new frame shows at once.

API: ``GET /api/state?annotator=`` (frames, the annotator's labels, progress, resume index),
``GET /api/frames/{i}/{ir|rgb}.png``, ``POST /api/label``, ``POST /api/undo``. A corrupt image is
answered with HTTP 422 and a message, recorded in ``problems``; the server keeps running.

Served on a socket, the app answers only requests whose Host header names this server (against
DNS rebinding, where a foreign page's name resolves to 127.0.0.1): the localhost names, the
address listened on and ``--allow-host`` names; listening on every interface (0.0.0.0, ::)
also allows any IP address and this machine's host name. A request body over
``max_body_bytes`` is answered with HTTP 413, counted as it arrives. A dataset's ``ir/`` is
used only when its stamp (:func:`uivnav.io.layout.ir_folder_problem`) matches frames.csv.
"""

from __future__ import annotations

import getpass
import io
import ipaddress
import re
import socket
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
from fastapi import FastAPI, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from PIL import Image
from pydantic import BaseModel, Field

from uivnav.actions import N_CLASSES, ActionTable
from uivnav.errors import UivnavError
from uivnav.io.frames import read_frames
from uivnav.io.layout import ir_folder_problem
from uivnav.label.frames import Dataset, load_ir, load_rgb, open_dataset
from uivnav.label.labels import (
    EXPERT_ANNOTATOR,
    LABELS_FILE,
    LabelStore,
    check_annotator,
)
from uivnav.perception.ir import DEFAULT_CMAP, colormap_lut

STATIC = Path(__file__).with_name("static")
LOCAL_HOSTS = ("localhost", "127.0.0.1", "::1")
ANY_ADDRESS = ("0.0.0.0", "::", "")  # listening on every interface
_HOST_NAME_RE = re.compile(r"[a-z0-9_.:-]+")
ClassId = Annotated[int, Field(ge=0, le=N_CLASSES - 1, strict=True)]

# Headless Chromium as root on a closed network (no background connections, no sandbox).
HEADLESS_CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)


class LabelIn(BaseModel):
    """``POST /api/label``: one label (an out-of-range class is answered with HTTP 422)."""

    frame_id: str
    yaw_class: ClassId
    pitch_class: ClassId
    annotator: str | None = None


class UndoIn(BaseModel):
    """``POST /api/undo``: retract the annotator's latest label."""

    annotator: str | None = None


def default_annotator() -> str:
    """The login name when it is a valid annotator name, else ``human``."""
    try:
        name = getpass.getuser()
        return check_annotator(name)
    except (UivnavError, OSError, KeyError):
        return "human"


@dataclass(frozen=True)
class LabelServerConfig:
    """Where and as whom to label; ``port = 0`` picks a free port."""

    dataset: Path  # the dataset folder
    annotator: str = field(default_factory=default_annotator)
    host: str = "127.0.0.1"  # address to listen on (0.0.0.0: every interface)
    port: int = 8765  # port (0: any free port)
    # a further host name the page may be opened by (the request's Host header); the
    # localhost names and the address listened on are always allowed
    allow_host: tuple[str, ...] = ()
    max_body_bytes: int = 1 << 20  # largest request body, bytes (larger: HTTP 413)
    prefetch: int = 8  # frames the page loads ahead
    max_depth_m: float | None = None  # IR depth scale; None: frames.csv max_range_m, else 20 m
    cmap: str = DEFAULT_CMAP  # IR colormap
    actions: ActionTable = field(default_factory=ActionTable)

    def __post_init__(self) -> None:
        object.__setattr__(self, "dataset", Path(self.dataset))
        check_annotator(self.annotator)
        if self.annotator == EXPERT_ANNOTATOR:
            raise UivnavError(
                f"annotator name {EXPERT_ANNOTATOR!r} is reserved for `uivnav autolabel`"
            )
        if not 0 <= self.port <= 65535:
            raise UivnavError(f"port must be in 0..65535, got {self.port}")
        if not 0 <= self.prefetch <= 64:
            raise UivnavError(f"prefetch must be in 0..64 frames, got {self.prefetch}")
        if self.max_depth_m is not None and not self.max_depth_m > 0:
            raise UivnavError(f"max_depth_m must be positive, got {self.max_depth_m}")
        size = self.max_body_bytes
        if isinstance(size, bool) or not isinstance(size, int) or not 1024 <= size <= 1 << 30:
            raise UivnavError(f"max_body_bytes must be in 1024..{1 << 30} bytes, got {size!r}")
        if isinstance(self.allow_host, str):
            raise UivnavError(f"allow_host must be a tuple of names, got {self.allow_host!r}")
        object.__setattr__(self, "allow_host", tuple(map(_allowed_name, self.allow_host)))
        colormap_lut(self.cmap)  # unknown or with grey entries: refused before the server starts


def _allowed_name(value) -> str:
    """An ``allow_host`` entry as :func:`host_name` gives it, or a UivnavError quoting it."""
    name = host_name(value) if isinstance(value, str) else None
    if name is None or not _HOST_NAME_RE.fullmatch(name):
        raise UivnavError(f"allow_host {value!r} is not a host name or IP address")
    return name


def host_name(header: str | None) -> str | None:
    """The host of a Host header without port, brackets, case or trailing dot; None when it
    is missing or malformed."""
    h = (header or "").strip().lower()
    if h.startswith("["):
        name, bracket, port = h[1:].partition("]")
        if not bracket:
            return None
    elif h.count(":") > 1:  # a bare IPv6 address
        name, port = h, ""
    else:
        name, colon, port = h.partition(":")
        port = colon + port
    if port and not re.fullmatch(r":\d*", port):
        return None
    return name.rstrip(".") or None


class HostGuard:
    """ASGI middleware: HTTP 400 for a request whose Host header names no allowed host.

    Allowed: :data:`LOCAL_HOSTS`, the address listened on and ``config.allow_host``, with any
    port (an SSH tunnel's local port differs); listening on :data:`ANY_ADDRESS`, also any IP
    address (an address, unlike a name, cannot be rebound to this server) and this machine's
    host name and fully qualified name.
    """

    def __init__(self, app, config: LabelServerConfig) -> None:
        self.app = app
        self.any_ip = config.host in ANY_ADDRESS
        names = {*LOCAL_HOSTS, host_name(config.host), *config.allow_host}
        if self.any_ip:
            names |= {host_name(socket.gethostname()), host_name(socket.getfqdn())}
        self.names = frozenset(names - {None})

    def allowed(self, name: str | None) -> bool:
        if name in self.names:
            return True
        if not self.any_ip or name is None:
            return False
        try:
            ipaddress.ip_address(name)
        except ValueError:
            return False
        return True

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http":
            hosts = [v.decode("latin-1") for k, v in scope["headers"] if k.lower() == b"host"]
            raw = hosts[0] if len(hosts) == 1 else ""
            name = host_name(raw)
            if not self.allowed(name):
                if not raw:
                    msg = "the request needs one Host header"
                elif name is None:
                    msg = f"Host header {raw!r} is malformed"
                else:
                    msg = (
                        f"host {raw!r} is not allowed (a guard against DNS rebinding); if you "
                        f"opened the page by that name, restart `uivnav label` with "
                        f"--allow-host {name}"
                    )
                await JSONResponse({"detail": msg}, status_code=400)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def check_ir_folder(root: Path) -> None:
    """Refuse a dataset whose ``ir/`` is not the finished IR of every frame of frames.csv (an
    interrupted or older ``uivnav ir``, or frames added since): the GUI would show it."""
    if not (root / "ir").is_dir():
        return
    problem = ir_folder_problem(root / "ir", read_frames(root)["frame_id"])
    if problem:
        raise UivnavError(
            f"{problem}: rebuild it with `uivnav ir --dataset {root}` (and the nets that made "
            "it), or remove it to label the IR of depth/ and seg/"
        )


class LabelSession:
    """The server's state: the dataset, its label store and the problems seen so far."""

    def __init__(self, config: LabelServerConfig) -> None:
        self.config = config
        check_ir_folder(config.dataset)
        self.dataset: Dataset = open_dataset(config.dataset, need=("ir",))
        self.store = LabelStore(self.dataset.root / LABELS_FILE)
        self.index = {fid: i for i, fid in enumerate(self.dataset.frame_ids)}
        self._bad: dict[str, str] = {}
        self._lock = threading.Lock()

    def annotator(self, name: str | None) -> str:
        name = name or self.config.annotator
        check_annotator(name)
        if name == EXPERT_ANNOTATOR and self.config.annotator != name:
            raise UivnavError(f"annotator name {EXPERT_ANNOTATOR!r} is reserved for autolabel")
        return name

    def problems(self) -> list[str]:
        with self._lock:
            bad = [f"frame {fid}: {msg}" for fid, msg in self._bad.items()]
        labels = [f"{LABELS_FILE} {p}" for p in self.store.problems]
        return self.dataset.problems + labels + bad

    def image_png(self, i: int, kind: str) -> bytes:
        """PNG bytes of frame ``i``'s IR or RGB; a corrupt image is recorded and re-raised."""
        if not 0 <= i < len(self.dataset):
            raise KeyError(i)
        fid = self.dataset.frame_ids[i]
        try:
            self._check_inside(fid, kind)
            if kind == "ir":
                img = load_ir(self.dataset, fid, self.config.max_depth_m, self.config.cmap)
            else:
                img = load_rgb(self.dataset, fid)
        except UivnavError as exc:
            with self._lock:
                self._bad[fid] = f"{kind} skipped: {exc}"
            raise
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(img)).save(buf, format="PNG", compress_level=1)
        return buf.getvalue()

    def _check_inside(self, fid: str, kind: str) -> None:
        """Refuse to serve an image whose real path (links resolved) leaves the dataset."""
        root = self.dataset.root.resolve()
        kinds = ("ir",) if kind == "ir" and self.dataset.ir_dir else ("depth", "seg")
        for k in kinds if kind == "ir" else (kind,):
            if not self.dataset.path(k, fid).resolve().is_relative_to(root):
                raise UivnavError(f"{k} image of frame {fid!r} lies outside the dataset folder")

    def state(self, annotator: str) -> dict:
        ids = self.dataset.frame_ids
        mine = self.store.labels(annotator)
        resume = next((i for i, f in enumerate(ids) if f not in mine), 0)
        table = self.config.actions
        return {
            "dataset": str(self.dataset.root),
            "name": self.dataset.root.name,
            "annotator": annotator,
            "total": len(ids),
            "frame_ids": ids,
            "labels": {f: [r.yaw_class, r.pitch_class] for f, r in mine.items() if f in self.index},
            "counts": self.store.counts(ids),
            "resume": resume,
            "yaw_labels": table.yaw_labels(),
            "pitch_labels": table.pitch_labels(),
            "n_classes": N_CLASSES,
            "prefetch": self.config.prefetch,
            "has_rgb": True,
            "problems": self.problems(),
        }


def create_app(config: LabelServerConfig):
    """The FastAPI app for one dataset (opening it raises UivnavError on a bad folder), with
    its body limit; :func:`serve` and :class:`BackgroundServer` put it behind a HostGuard."""
    session = LabelSession(config)
    app = FastAPI(
        title="UIVNav labeller",
        docs_url=None,
        redoc_url=None,
        max_body_size=config.max_body_bytes,
    )
    app.state.session = session
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError):
        parts = []
        for err in exc.errors():
            where = ".".join(str(x) for x in err.get("loc", ())[1:]) or "request"
            got = f" (got {err['input']!r})" if "input" in err and where != "request" else ""
            parts.append(f"{where}: {err.get('msg', 'invalid')}{got}")
        return JSONResponse({"detail": "; ".join(parts)}, status_code=422)

    @app.exception_handler(UivnavError)
    async def _user_error(_request: Request, exc: UivnavError):
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.get("/")
    def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    def state(annotator: Annotated[str | None, Query()] = None):
        return session.state(session.annotator(annotator))

    @app.get("/api/frames/{i}/{kind}.png")
    def frame(i: int, kind: str):
        if kind not in ("ir", "rgb"):
            raise HTTPException(404, f"unknown image kind {kind!r}; use ir or rgb")
        try:
            png = session.image_png(i, kind)
        except KeyError:
            n = len(session.dataset)
            raise HTTPException(404, f"no frame {i}; the dataset has {n}") from None
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=600"})

    @app.post("/api/label")
    def label(body: LabelIn):
        annotator = session.annotator(body.annotator)
        if body.frame_id not in session.index:
            raise HTTPException(404, f"frame {body.frame_id!r} is not in the dataset")
        row = session.store.label(body.frame_id, body.yaw_class, body.pitch_class, annotator)
        return {
            "frame_id": row.frame_id,
            "index": session.index[row.frame_id],
            "yaw_class": row.yaw_class,
            "pitch_class": row.pitch_class,
            "time": row.time,
            "counts": session.store.counts(session.dataset.frame_ids),
        }

    @app.post("/api/undo")
    def undo(body: UndoIn):
        annotator = session.annotator(body.annotator)
        try:
            row = session.store.undo(annotator)
        except UivnavError as exc:
            raise HTTPException(409, str(exc)) from None
        return {
            "frame_id": row.frame_id,
            "index": session.index.get(row.frame_id),
            "yaw_class": row.yaw_class,
            "pitch_class": row.pitch_class,
            "counts": session.store.counts(session.dataset.frame_ids),
        }

    @app.get("/api/problems")
    def problems():
        return {"problems": session.problems()}

    return app


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port``; a port in use is a one-line UivnavError."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(128)
    except OSError as exc:
        sock.close()
        if exc.errno == 98:  # EADDRINUSE
            raise UivnavError(
                f"port {port} on {host} is in use; pick another with --port"
            ) from None
        raise UivnavError(f"cannot listen on {host}:{port} ({exc.strerror})") from None
    return sock


def _uvicorn(app, config: LabelServerConfig):
    """The uvicorn server of ``app``, behind its :class:`HostGuard`."""
    import uvicorn

    return uvicorn.Server(uvicorn.Config(HostGuard(app, config), log_level="warning"))


class BackgroundServer:
    """The labeller in a thread (tests, screenshots): ``with BackgroundServer(cfg) as srv:``."""

    def __init__(self, config: LabelServerConfig) -> None:
        self.app = create_app(config)
        self.sock = bind(config.host, config.port)
        host, port = self.sock.getsockname()[:2]
        self.url = f"http://{host}:{port}/"
        self._server = _uvicorn(self.app, config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )

    def __enter__(self) -> BackgroundServer:
        import time

        self._thread.start()
        deadline = time.monotonic() + 10.0
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise UivnavError("the labelling server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
        self.sock.close()


def serve(config: LabelServerConfig) -> None:
    """Open the dataset, bind the port and serve until Ctrl+C."""
    app = create_app(config)
    sock = bind(config.host, config.port)
    host, port = sock.getsockname()[:2]
    session: LabelSession = app.state.session
    counts = session.store.counts(session.dataset.frame_ids)
    mine = counts.get(config.annotator, 0)
    print(
        f"labelling {len(session.dataset)} frames of {session.dataset.root} as "
        f"{config.annotator!r} ({mine} labelled so far); open http://{host}:{port}/ "
        "(Ctrl+C to stop)",
        flush=True,
    )
    for problem in session.problems()[:10]:
        print(f"  skipped: {problem}", flush=True)
    try:
        _uvicorn(app, config).run(sockets=[sock])
    finally:
        sock.close()


def screenshot(config: LabelServerConfig, out: Path, size: tuple[int, int] = (1280, 730)) -> Path:
    """Save a PNG of the GUI as headless Chromium shows it (needs Debian's ``chromium``)."""
    import shutil
    import subprocess
    import tempfile

    browser = next(
        (p for p in ("chromium", "chromium-browser", "google-chrome") if shutil.which(p)), None
    )
    if browser is None:
        raise UivnavError("a screenshot needs Chromium (apt-get install chromium)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.png")
    with BackgroundServer(config) as srv, tempfile.TemporaryDirectory() as profile:
        cmd = [
            browser,
            *HEADLESS_CHROMIUM_FLAGS,
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            "--virtual-time-budget=5000",
            f"--screenshot={tmp}",
            srv.url,
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0 or not tmp.is_file():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        raise UivnavError(f"chromium could not take the screenshot ({tail[0]})")
    tmp.replace(out)
    return out
