"""sim-vehicle's surge and yaw limits: it ramps its speed, cannot stop at once, turns in place."""

import math

import numpy as np
import pytest

from uivnav.deploy.sim_vehicle import SimVehicle, SimVehicleConfig
from uivnav.sim.vehicle import VehicleConfig
from uivnav.sim.world import SiteMap, StartPose


def test_sim_vehicle_ramps_its_speed_and_turns_in_place():
    site = SiteMap("flat", np.zeros((40, 40), np.uint8), 1.0, start=StartPose(5.0, 20.0, 0.0, 3.0))
    sim = SimVehicle(site, SimVehicleConfig(vehicle=VehicleConfig(max_yaw_rate_dps=4.0)))
    sim.armed = True
    sim._last_override = math.inf  # the pilot input never goes stale here
    sim.channels[4] = 1600  # forward at cruise (gain 100 µs, surge_command 1)
    sim._physics(1.0, 0.0)
    assert sim.surge_speed == pytest.approx(0.25)  # 0.25 m/s² from rest
    sim._physics(1.0, 0.0)
    sim._physics(1.0, 0.0)
    assert sim.surge_speed == pytest.approx(0.5)
    x = sim.pose.x
    sim.channels[4], sim.channels[3] = 1500, 1900  # stop; yaw 4 steps (20° a period)
    for _ in range(4):
        sim._physics(0.5, 0.0)
    assert sim.surge_speed == 0.0 and 0.3 < sim.pose.x - x < 0.55  # braked over a distance
    x, y, heading = sim.pose.x, sim.pose.y, sim.pose.heading
    sim._physics(1.0, 0.0)
    assert (sim.pose.x, sim.pose.y) == (x, y)  # turning in place
    turn = abs(math.remainder(sim.pose.heading - heading, 2 * math.pi))
    assert turn == pytest.approx(math.radians(4.0))  # 10° asked, the 4°/s yaw-rate cap
    sim.armed = False
    sim._physics(0.1, 0.0)
    assert sim.surge_speed == 0.0
