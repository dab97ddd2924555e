# @package _global_
# Your own mesh: scene=file scene.path=part.stl scene.scale=0.001
scene:
  _target_: ipp.scenes.from_file
  path: ???               # STL / OBJ / PLY, z up
  scale: 1.0              # factor to metres
  unmapped_below: null    # facets with centre below this height (m) are not mapped
  box: null               # flight box [[xmin, ymin, zmin], [xmax, ymax, zmax]]; null = bounds + 8 m
  name: null
  start: null             # [x, y, z, yaw] (m, rad) inside the box; null = the library pose nearest the box's low corner
  lattice: null           # a ring of viewpoints, yaw facing its axis (the authors' library), e.g.
                          # {center: [0, 0], radius: 10, azimuths: 8, heights: [4, 8, 12, 16, 20, 24]}
  coverage_lattice: null  # the coverage sweep's ring, same form; null = lattice
budget: 120.0
