"""Readings a controller gets besides the camera frame, the same in the simulator and on a
vehicle: the attitude the autopilot reports (ArduSub's ATTITUDE message)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Attitude:
    """Heading ψ (rad, CCW from east, the world frame of docs/design.md) and pitch θ (rad, nose
    up). ArduSub reports yaw clockwise from north: ψ = π/2 − yaw."""

    heading: float
    pitch: float = 0.0
