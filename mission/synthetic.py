"""Generated missions of any size, for benchmarks and scaling tests.

N radars scattered over a 24 km square south-west of the phantom, which flies north-east,
away from all of them, to one waypoint; the paper's limits; every UAV starts close to the
parallel formation (``r/R`` within 10 % of ``v_i/v``) so every heading root exists.
"""

from __future__ import annotations

import numpy as np

_HEAD = """name = "synthetic-{n}"
description = "generated: {n} radar-UAV pairs, seed {seed}"

[origin]
lat = 47.397742
lon = 8.545594
alt = 488.0

[phantom]
x = 30000.0
y = 25000.0
heading = 0.0
speed = 400.0
alt = 6000.0

[phantom.limits]
speed_min = 360.0
speed_max = 440.0
min_turn_radius = 5000.0
force_max = 0.7
torque_max = 0.04

[[phantom.waypoints]]
x = 60000.0
y = 45000.0

[uav_limits]
speed_min = 85.0
speed_max = 115.0
min_turn_radius = 1500.0
force_max = 0.7
torque_max = 0.04

[planner]
max_time = {max_time}

[planner.gains]
k_w = 0.3
k_beta = 0.05
k_v = 0.1
k_wi = 1.0
"""


def mission_text(n: int, seed: int = 0, max_time: float = 300.0) -> str:
    """TOML text of a generated mission with ``n`` radar-UAV pairs."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-12000.0, 12000.0, size=(n, 2))
    lam = 0.25 * rng.uniform(0.9, 1.1, size=n)
    parts = [_HEAD.format(n=n, seed=seed, max_time=max_time)]
    for i in range(n):
        parts.append(f'[[radars]]\nid = "R{i + 1}"\nx = {xy[i, 0]:.1f}\ny = {xy[i, 1]:.1f}\n')
    for i in range(n):
        parts.append(f'[[uavs]]\nid = "U{i + 1}"\nradar = "R{i + 1}"\n'
                     f"los_fraction = {lam[i]:.6f}\nspeed_ratio = 0.25\n"
                     f"alt = {1000.0 + 10.0 * (i % 100):.1f}\n")
    return "\n".join(parts)
