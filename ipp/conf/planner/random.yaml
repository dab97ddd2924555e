# §V-A random baseline.
_target_: ipp.planners.RandomPlanner
waypoints: 4
max_range: 16.0         # m (planners.all.max_range: one override for ipp and random)
