# §V-A coverage baseline: set cover of the library, flown as one sweep.
_target_: ipp.planners.CoveragePlanner
order: auto             # spiral (tank) | tour (nearest neighbour + 2-opt) | auto: the scene's preference
band: 6.0               # m, height bands of the spiral
