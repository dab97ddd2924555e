# §V-A random baseline.
_target_: ipp.planners.RandomPlanner
waypoints: 4
max_range: 16.0         # m (planners.all.max_range: one override for ipp and random)
revisit_current: false  # the pose the UAV is at is a candidate too (authors; planners.all.revisit_current)
