# @package _global_
# Paper Fig. 4: ipp vs coverage vs random on the tank, mGP prior, 30 trials each.
defaults:
  - override /scene: cylinder
  - override /prior: mgp
experiment_name: planners
hydra:
  sweeper:
    params:
      planner: ipp,coverage,random
