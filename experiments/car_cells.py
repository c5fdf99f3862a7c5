"""How many cells a simulated car fills: one car as a single box or as `vehicle`'s stacked
boxes, on a straight test road at three distances, one av2 sweep; the drivable cells with a
point 0.3-2.5 m above the road (traffic_bands.standing_cells) against its ~97 footprint cells.

    PYTHONPATH=.:tests/sim python experiments/car_cells.py
"""

import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_worlds import straight_road  # noqa: E402
from traffic_bands import standing_cells  # noqa: E402

from autolabel.grid import BevGrid  # noqa: E402
from autolabel.sim.clutter import oriented_box  # noqa: E402
from autolabel.sim.lidar import build_lidar  # noqa: E402
from autolabel.sim.scene_sim import SimConfig, simulate_scene  # noqa: E402
from autolabel.sim.traffic import vehicle  # noqa: E402
from autolabel.world import Obstacle  # noqa: E402

grid = BevGrid()
lidar = build_lidar("av2")
for x in (8.0, 15.0, 25.0):
    for name, obs in [
        ("box", (Obstacle(oriented_box(np.array([x, -2.0]), 0.0, 4.6, 1.9), 1.6, "car"),)),
        ("tiers", vehicle(np.array([x, -2.0]), 0.0, 1.6)),
    ]:
        w = straight_road(length_m=200, parked_car_x_m=None, half_width_m=5.0)
        w = dataclasses.replace(w, obstacles=obs, trajectory=None)
        ((pose, sw),) = itertools.islice(
            simulate_scene(
                w,
                seconds=1,
                lidar=lidar,
                seed=0,
                config=SimConfig(clutter=False, traffic=None, speed_mps=(0.1, 0.1)),
            ),
            1,
        )
        p = sw.points
        xyz = lidar.extrinsic().apply(np.stack([p["x"], p["y"], p["z"]], 1).astype(float))
        pts = np.column_stack([xyz, p["intensity"]]).astype(np.float32)
        inv = pose.inverse()
        st = standing_cells(pts, grid)
        # car footprint in ego frame
        c = inv.apply(np.array([[x, -2.0, 0]]))[0]
        cells = st.sum()
        print(
            f"{name} car at map x {x}, ego-frame x {c[0]:.1f}: standing cells {cells} (footprint ~97)"
        )
