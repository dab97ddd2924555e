# @package _global_
# Paper Fig. 7-8: the airliner, ipp planner (add planner=ipp,coverage,random to compare), 30 trials.
defaults:
  - override /scene: airliner
  - override /planner: ipp
experiment_name: airliner
