# Issue 28 item 1: the whole remaining budget planned before take-off (ipp.planners.tour), flown without replanning.
_target_: ipp.planners.tour.GlobalPlanner
max_range: 16.0         # m, line of sight and range of each hop (as ipp's greedy; planners.all.max_range)
anneal_steps: 100       # simulated-annealing moves over viewpoint sequences, from the chained greedy (0: the greedy)
temperature: 0.01       # the anneal's first temperature, a fraction of the chained greedy's gain (cooled to 1e-3 of it)
iterations: 20          # CMA-ES generations over the whole trajectory's free positions (0: fly the tour)
sigma: 1.5              # m per axis, CMA-ES's first step
population: null        # null = pycma's default (4 + 3 ln(dimension))
optimize: true          # false: fly the tour's trajectory (no CMA-ES)
replan_every: null      # null: never replan | s of flight after which it plans the rest again
