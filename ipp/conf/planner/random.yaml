# §V-A random baseline.
_target_: ipp.planners.RandomPlanner
waypoints: 4
max_range: ${options.max_range}  # m (config.yaml options: one override for every planner)
