"""Replan wall time of ipp with 1, 2, 3 UAVs on the tank (one trial each, 40 s budget, one BLAS thread).

Usage: python experiments/fleet_cost.py  (about 50 s on 2 cores; scene caches as a sweep's)
"""
import time

import numpy as np
from threadpoolctl import threadpool_limits

from ipp.fields import heat
from ipp.fleet import FleetSettings, run_fleet
from ipp.planners import World
from ipp.planners.informative import InformativePlanner
from ipp.priors import mgp
from ipp.scenes import cylinder_tank

threadpool_limits(1)
scene = cylinder_tank(margin=8.0)
world, prior, truth = World.build(scene), mgp(scene), heat(scene, 0)
for n in (1, 2, 3):
    t = time.perf_counter()
    r = run_fleet(world, InformativePlanner(), prior, truth, 40.0, np.random.default_rng(1), np.random.default_rng(2),
                  settings=FleetSettings(size=n))
    plans = {(x["uav"], x["replan"]): x["plan_s"] for x in r.records if x["replan"] > 0}
    v = np.array(list(plans.values()))
    print(f"N={n}: {len(v)} replans, plan_s median {np.median(v):.2f} s, max {v.max():.2f} s, "
          f"trial {time.perf_counter() - t:.1f} s, closest {r.min_separation:.2f} m, fallbacks {r.fallbacks}",
          flush=True)
