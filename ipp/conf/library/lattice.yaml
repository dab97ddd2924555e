# The authors' library: the scene's ring lattice scene.info["lattice"] (the tank: 8 azimuths at r 10 m ×
# heights 4:4:24 m, 48 poses, yaw facing the axis; scene=file: scene.lattice) is THE library of every
# planner (ipp.viewpoints.lattice_library). spacing / band (the shell's) are then unused; the
# best-yaw table (n_yaws, yaw_spacing) is still built: CMA-ES needs a yaw at free positions.
defaults:
  - shell
  - _self_

kind: lattice
