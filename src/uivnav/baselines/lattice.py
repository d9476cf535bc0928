"""Obstacle-free transits flyable by the vehicle: A* over its own motion primitives.

A state is a position and a heading on the lattice of headings the vehicle can hold (a base
angle plus multiples of δ); a move is one control period: change the heading by −3δ..3δ, then
surge one step. Every planned path is therefore flyable with the action classes, at the
vehicle's speed and turn radius. A state is free when its cell keeps ``clearance_m`` from every
obstacle cell and from the site edge (the :class:`Clearance` grid); between two states, one step
apart, the path then keeps at least ``clearance_m`` − step/2. The search is weighted A* (weight
2, no re-expansion) on the straight-line distance, so paths are good rather than shortest.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy import ndimage

from uivnav.sim.vehicle import VehicleConfig
from uivnav.sim.world import OBSTACLE, SiteMap


class Clearance:
    """Distance (m) from each cell to the nearest obstacle cell or the site edge."""

    def __init__(self, site: SiteMap) -> None:
        blocked = np.pad(site.classes == OBSTACLE, 1, constant_values=True)
        cells = ndimage.distance_transform_edt(~blocked)[1:-1, 1:-1]
        self.grid = np.maximum(cells - 0.5, 0.0) * site.resolution_m
        self.site = site

    def at(self, x: float, y: float) -> float:
        site = self.site
        if not site.inside(x, y):
            return 0.0
        return float(
            self.grid[site.rows - 1 - int(y / site.resolution_m), int(x / site.resolution_m)]
        )


def lattice_transit(
    clearance: Clearance,
    seeds: list[tuple[float, float, float, float]],
    goal: tuple[float, float],
    accept,
    vehicle: VehicleConfig,
    *,
    heading_base: float,
    clearance_m: float,
    escape: bool = False,
    cell_m: float = 0.5,
    max_expansions: int = 40000,
) -> tuple[np.ndarray, int, float] | None:
    """A flyable path from one of ``seeds`` to a state that ``accept`` takes.

    ``seeds`` are ``(x, y, heading, cost)`` starts (headings are snapped to the lattice).
    ``accept(x, y, heading)`` returns None for a non-goal state, else the cost of ending there
    (e.g. a penalty for joining a lane late); ``goal`` steers the heuristic. Returns ``(points
    K×2 from the seed on, seed index, heading of the last state)`` or None when no path is found
    within ``max_expansions``. With ``escape`` (a vehicle starting closer to an obstacle than
    ``clearance_m``) the first seed is taken as it is and, within a metre per metre of it, the
    path may stay as close as the seed is.
    """
    delta = math.radians(vehicle.actions.yaw_delta_deg)
    n_head = max(1, round(2 * math.pi / delta))
    step = vehicle.step_length_m
    dxs = [step * math.cos(heading_base + k * delta) for k in range(n_head)]
    dys = [step * math.sin(heading_base + k * delta) for k in range(n_head)]
    turn_cost = [step + 0.02 * abs(j) for j in range(-3, 4)]
    gx, gy = goal
    site = clearance.site
    inv_res, inv_cell = 1.0 / site.resolution_m, 1.0 / cell_m
    width, height, cols, top = site.width_m, site.height_m, site.cols, site.rows - 1
    ok = (clearance.grid >= clearance_m).ravel().tolist()
    sx, sy = seeds[0][:2]
    near = max(clearance.at(sx, sy) - 0.05, 0.0)
    flat = clearance.grid.ravel()
    span = (int(width * inv_cell) + 2) * n_head

    def free(x: float, y: float) -> bool:
        if not (0.0 <= x < width and 0.0 <= y < height):
            return False
        i = (top - int(y * inv_res)) * cols + int(x * inv_res)
        if ok[i]:
            return True
        return escape and flat[i] >= min(clearance_m, near + math.hypot(x - sx, y - sy))

    def key_of(x: float, y: float, k: int) -> int:
        return (int(y * inv_cell + 0.5) * span) + int(x * inv_cell + 0.5) * n_head + k

    heap: list = []
    best: dict = {}
    parent: dict = {}
    counter = 0
    for i, (x, y, heading, cost) in enumerate(seeds):
        k = round((heading - heading_base) / delta) % n_head
        key = key_of(x, y, k)
        if not free(x, y) or best.get(key, math.inf) <= cost:
            continue
        best[key] = cost
        parent[key] = (None, x, y, i)
        counter += 1
        f = cost + 2.0 * math.hypot(x - gx, y - gy)
        heapq.heappush(heap, (f, cost, counter, False, x, y, k, key))

    def path_to(key, k):
        points = []
        while key is not None:
            up, px, py, seed = parent[key]
            points.append((px, py))
            key = up
        return np.array(points[::-1]), seed, heading_base + k * delta

    expansions = 0
    closed: set = set()
    goal_found = None  # (cost, key, heading index) of the cheapest goal state met so far
    hypot, push, pop = math.hypot, heapq.heappush, heapq.heappop
    while heap:
        _, g, _, is_goal, x, y, k, key = pop(heap)
        if is_goal:
            return path_to(key, k)
        if key in closed or g > best[key]:
            continue
        closed.add(key)
        penalty = accept(x, y, heading_base + k * delta)
        if penalty is not None:
            counter += 1
            push(heap, (g + penalty, g, counter, True, x, y, k, key))
            if goal_found is None or g + penalty < goal_found[0]:
                goal_found = (g + penalty, key, k)
        expansions += 1
        if expansions > max_expansions:
            return None if goal_found is None else path_to(goal_found[1], goal_found[2])
        for j in range(7):
            k2 = (k + j - 3) % n_head
            x2, y2 = x + dxs[k2], y + dys[k2]
            if not free(x2, y2):
                continue
            key2 = key_of(x2, y2, k2)
            g2 = g + turn_cost[j]
            if g2 < best.get(key2, math.inf) and key2 not in closed:
                best[key2] = g2
                parent[key2] = (key, x2, y2, None)
                counter += 1
                push(
                    heap, (g2 + 2.0 * hypot(x2 - gx, y2 - gy), g2, counter, False, x2, y2, k2, key2)
                )
    return None if goal_found is None else path_to(goal_found[1], goal_found[2])
