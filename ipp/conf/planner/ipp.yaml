# §IV-D: greedy viewpoint search (Alg. 1), then CMA-ES over the free waypoints.
_target_: ipp.planners.InformativePlanner
waypoints: 4
max_range: 16.0
iterations: 45
sigma: 5.0
population: null        # null = pycma's default (10 for 9-D)
optimize_yaw: false
collision_weight: 100.0
optimize: true
