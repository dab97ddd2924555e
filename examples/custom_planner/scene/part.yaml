# @package _global_
# The pump housing of part.stl (made by make_part.py): scene=part. The path is relative to the folder the
# sweep runs in (run.sh runs in this folder, so the configuration hash does not depend on where it lives);
# from elsewhere: scene.path=/abs/path/part.stl.
scene:
  _target_: ipp.scenes.from_file
  path: part.stl
  scale: 1.0              # the STL is in metres
  unmapped_below: 0.1     # the base's underside rests on the ground: not mapped
  box: null               # flight box: the mesh bounds grown by the camera's range
  name: part
  start: null             # the library pose nearest the box's low corner
  lattice: null
  coverage_lattice: null
budget: 60.0              # s of flight: 12 images at 0.2 Hz
