# @package _global_
# CI smoke sweep: a coarse tank, 20 s budget, 2 trials of each planner.
defaults:
  - override /scene: cylinder
experiment_name: smoke
trials: 2
budget: 20.0
scene:
  facets: 400
hydra:
  sweeper:
    params:
      planner: ipp,coverage,random
