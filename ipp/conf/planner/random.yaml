# §V-A random baseline.
_target_: ipp.planners.RandomPlanner
waypoints: 4
max_range: 16.0
