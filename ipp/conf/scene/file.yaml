# @package _global_
# Your own mesh: scene=file scene.path=part.stl scene.scale=0.001
scene:
  _target_: ipp.scenes.from_file
  path: ???               # STL / OBJ / PLY, z up
  scale: 1.0              # factor to metres
  unmapped_below: null    # facets with centre below this height (m) are not mapped
  box: null               # flight box [[xmin, ymin, zmin], [xmax, ymax, zmax]]; null = bounds + 8 m
  name: null
budget: 120.0
