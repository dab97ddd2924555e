# @package _global_
# Paper Fig. 6: mGP vs identity vs random SPD priors, ipp planner, tank, 30 trials each.
defaults:
  - override /scene: cylinder
  - override /planner: ipp
experiment_name: priors
hydra:
  sweeper:
    params:
      prior: mgp,identity,spd
