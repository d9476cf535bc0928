"""Help text of config fields that carry no comment or docstring of their own yet.

A field's own comment or docstring always wins (and is where new help belongs): these fill
in for configs whose modules were being reworked when the CLI became generated. ``"*"``
applies to a field of that name in any config.
"""

from __future__ import annotations

FIELD_HELP: dict[str, dict[str, str]] = {
    "*": {"progress": "progress bar on stderr"},
    "uivnav.deploy.loop.LoopConfig": {
        "rate_hz": "control rate in Hz (paper: 0.5)",
        "frame_timeout_s": "stale-frame failsafe, s",
        "heartbeat_timeout_s": "lost-link failsafe, s",
        "grace_s": "neutral → disarm delay, s",
        "first_frame_timeout_s": "wait for the first frame, s",
        "poll_hz": "frame-source polling rate, Hz",
        "frame_size": "frame size W H the policy expects (default: the policy's)",
        "resize": "centre-crop + resize frames of another size",
        "mode": "ArduSub mode set before arming",
        "dry_run": "connect, but never arm or send",
        "max_ticks": "stop after N control ticks",
        "duration_s": "stop after S seconds",
    },
    "uivnav.deploy.loop.DeployConfig": {
        "source": "sim:HOST:PORT | folder:DIR | blueos[:PORT] | ros2:/topic | device index | "
        "video file | stream URL",
        "vehicle": "mavlink:CONNECTION (BlueOS: mavlink:udpin:0.0.0.0:14550; serial: "
        "mavlink:/dev/ttyACM0[,BAUD]) or dry-run",
        "navigator": "default: the shipped Navigator; hold: constant straight-and-level, for "
        "testing the link only (it does not navigate)",
        "record": "MCAP recording of IR, actions, PWM",
        "record_camera": "record the RGB frames too (--no-camera-record: IR only)",
        "status_line": "a status line per tick on stderr",
        "connect_timeout_s": "heartbeat wait, s",
    },
    "uivnav.evaluate.reproduce.ReproduceConfig": {
        "out": "output folder",
        "profile": "tiny | quick | paper",
        "device": "cpu | cuda",
        "seed": "seed of every stage",
        "ship": "copy the models into the package",
        "models_dir": "where --ship copies the models",
    },
    "uivnav.label.expert.ExpertConfig": {
        "target_altitude_m": "survey altitude, m",
        "step_m": "path length per control period, m",
        "look_ahead_m": "how far each candidate path is judged, m",
        "turn_steps": "periods a candidate path keeps its turn",
        "swath_m": "σ of an OOI pixel's weight by its distance from the path, m",
        "range_scale_m": "distance discount of OOI along the path, m",
        "danger_m": "paths blocked closer than this are out, m",
        "corridor_m": "half-width of the corridor an obstacle blocks, m",
        "clearance_m": "obstacles higher than altitude − this block a path, m",
        "min_ooi_m2": "less OOI area in view than this: search, m²",
        "straight_margin": "near-tie margin within which the smaller turn wins",
        "search": "with no OOI in view: left | right (sweep) | straight",
        "max_pitch_deg": "largest target pitch, deg",
        "climb_steps": "periods to regain the survey altitude",
        "pixel_stride": "use every n-th pixel of the frame",
        "confined": "confined-water rules: slow, stop and turn in place near walls",
        "period_s": "control period, s (for the surge profile)",
        "surge_accel_mps2": "surge acceleration and braking, m/s²",
        "wall_corridor_m": "half-width of the clearance corridor along a bearing, m",
        "wall_margin_m": "clearance kept beyond the braking distance, m",
        "resume_m": "turning in place ends at this clearance ahead, m",
    },
    "uivnav.label.expert.AutolabelConfig": {
        "dataset": "the dataset folder",
        "use_attitude": "take the pitch from frames.csv pitch_deg (--no-attitude: estimate it "
        "from the seabed)",
        "batch": "frames labelled per batch",
    },
    "uivnav.sim.camera.CameraConfig": {
        "width": "image width, px",
        "height": "image height, px",
        "hfov_deg": "horizontal field of view, deg",
        "vfov_deg": "vertical field of view, deg",
        "tilt_down_deg": "tilt below horizontal, deg",
        "max_range_m": "depth clip range, m",
    },
    "uivnav.perception.dataset.DatasetConfig": {
        "out": "dataset folder",
        "sites": "procedural sites",
        "tanks": "walled test tanks (12–30 m across, after the sites)",
        "ooi": "OOI kind: oyster | rock",
        "seed": "site and frame seed",
        "width": "image width, px",
        "height": "image height, px",
        "site_size_m": "site size W,H, m",
        "altitude_m": "survey altitude range, m",
        "max_pitch_deg": "largest camera pitch, deg",
        "step_m": "step range of the random survey walk, m",
    },
    "uivnav.perception.train.TrainConfig": {
        "out": "output folder",
        "preset": "net size: tiny (tests), quick (2 CPU cores), paper (GPU)",
        "batch_size": "frames per batch",
        "lr": "Adam learning rate",
        "min_lr_factor": "cosine decay ends at lr × this",
        "val_fraction": "share of sites held out",
        "max_frames": "use at most this many frames",
        "seed": "split, initialisation and shuffling seed",
        "threads": "torch CPU threads",
        "grad_weight": "weight of the gradient-matching term (--depth-loss berhu+grad)",
        "usable_range_m": "range of the validation metrics, m",
    },
    "uivnav.policy.dagger.DaggerConfig": {
        "dataset": "dataset folder (appended to)",
        "out": "output folder",
        "rounds": "DAgger rounds",
        "profile": "tiny | quick | paper",
        "policy": "start policy .pt (default: train behaviour cloning first)",
        "sites": "collection sites per round (default: the profile's)",
        "eval_sites": "held-out evaluation sites (default: the profile's)",
        "steps": "control steps per flight (default: the profile's)",
        "epochs": "fine-tuning epochs per round (default: the profile's)",
        "site_size_m": "generated site size W,H, m (default: the profile's)",
        "controller": "gt-ir: ground-truth IR (fast); nets: the perception nets (UIVNav)",
        "depth_model": "with --controller nets (default: the shipped models)",
        "seg_model": "with --controller nets (default: the shipped models)",
        "ooi": "OOI kind: oyster | rock",
        "seed": "site, flight and training seed",
    },
}


def field_help(cls: type, name: str) -> str | None:
    """The fallback help of field ``name`` of ``cls`` (None: none)."""
    key = f"{cls.__module__}.{cls.__qualname__}"
    return FIELD_HELP.get(key, {}).get(name) or FIELD_HELP["*"].get(name)
