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
revisit_current: false  # the pose the UAV is at is a greedy candidate too (authors; planners.all.revisit_current)
flown: best_seen        # best_seen = the best CMA-ES candidate if it beats the greedy plan | last_generation = CMA-ES's
                        # result, always (authors; a plan failing the flight check or out of reach: greedy, counted)
# The CMA-ES objective's rules (ipp.planners.objective; issue 27 row 2), ours | the authors' code's:
objective_period_floor: false      # false: gain / T | true: gain / max(T, 1/f)
objective_collision: paper         # paper: -collision_weight per 0.25 m sample below the radius (box, ground are
                                   # obstacles) | authors: -10 per 1 s sample, nearest mesh-only ESDF node <= radius
objective_max_images: null         # null | N: more than N images is the worst score (authors: 10, their +inf)
objective_outside_box: collision   # collision: the box faces are obstacles | score_100: an image outside, -100
objective_past_budget: dropped     # dropped: images after the budget earn nothing | counted (authors)
objective_gain_facets: mapped      # mapped: the gain over mapped facets | authors: CMA-ES over facets of mean >= 0,
                                   # the greedy over all facets (map=dense)
