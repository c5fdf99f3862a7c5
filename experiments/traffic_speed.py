"""CPU cost of the road users: seconds of CPU per simulated sweep with and without them.

python experiments/traffic_speed.py MAP_SPEC LIDAR   (e.g. urban:100 vlp32)
"""

import itertools
import sys
import time

from autolabel.maps import load_world
from autolabel.sim.lidar import build_lidar
from autolabel.sim.scene_sim import SimConfig, iter_scene

w = load_world(sys.argv[1], seed=0)
for name, cfg in [("none", SimConfig(traffic=None)), ("new", SimConfig())]:
    t0 = time.process_time()
    it = iter_scene(w, seconds=14, lidar=build_lidar(sys.argv[2]), seed=900, config=cfg)
    next(it)
    t1 = time.process_time()
    for _ in itertools.islice(it, 20):
        pass
    t2 = time.process_time()
    print(name, f"setup {t1 - t0:.1f} s CPU, {(t2 - t1) / 20 * 1000:.0f} ms CPU per sweep")
