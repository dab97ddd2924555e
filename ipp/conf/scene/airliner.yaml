# @package _global_
# A Boeing-747-like airliner (§V-C, Fig. 7-8): 3616 facets, budget 240 s.
scene:
  _target_: ipp.scenes.airliner
  length: 70.7
  span: 64.0
  height: 16.0
  facets: 3616
  start: null            # [x, y, z, yaw] (m, rad) inside the box; null = 5 m ahead of the nose, facing it
  cache: null            # where a mesh above 20k facets is cached: the sweep passes cache_dir (not hashed)
budget: 240.0
