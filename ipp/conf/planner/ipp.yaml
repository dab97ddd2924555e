# §IV-D: greedy viewpoint search (Alg. 1), then CMA-ES over the free waypoints.
_target_: ipp.planners.InformativePlanner
waypoints: 4
max_range: 16.0         # m, the greedy's candidates (authors: 12 in the Fig. 4 commit, 16 later; planners.all.max_range)
greedy_time: nfabian     # Alg. 1 TIME: nfabian = max(segment time, 1/f) | authors = max(d / v_max, 1/f)
iterations: 45
sigma: 5.0
population: null        # null = pycma's default (10 for 9-D)
optimize_yaw: false
collision_weight: 100.0
optimize: true
