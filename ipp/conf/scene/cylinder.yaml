# @package _global_
# The paper's cylinder storage tank (§V), budget 120 s. `facets` is the paper's count, a target: the mesher
# meets it to within a ring, 2224 facets (2190 requested), of which the flat bottom's are unmapped.
scene:
  _target_: ipp.scenes.cylinder_tank
  radius: 6.0
  height: 20.0
  dome_height: 1.2
  facets: 2190
  start: null            # [x, y, z, yaw] (m, rad) inside the box; null = the authors' (4 m off the wall at 225°, 4 m up)
budget: 120.0
