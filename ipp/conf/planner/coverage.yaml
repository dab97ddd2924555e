# §V-A coverage baseline: viewpoints chosen once, flown as one sweep (ipp.planners.coverage).
_target_: ipp.planners.CoveragePlanner
viewpoints: budgeted    # cover: set cover of what the library sees | budgeted: the floor(B·f) viewpoints
                        # imaging the most mapped area | ring: the scene's sweep ring (tank: the authors' 32)
order: auto             # spiral | tour (nearest neighbour + 2-opt) | auto: spiral for ring, else tour
band: 6.0               # m, height bands of the spiral
