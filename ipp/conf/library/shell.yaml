# §IV-D.2 / §IV-E.1 viewpoint library of every planner: a shell of poses around any surface
# (ipp.viewpoints.build_library), and the best-yaw table CMA-ES reads at free positions.
kind: shell              # shell | lattice (library=lattice)
spacing: 4.0             # m between candidate viewpoints
band: [3.0, 5.0]         # m from the surface
n_yaws: 36               # yaw candidates for the best-yaw search
yaw_spacing: 1.5         # m between nodes of the best-yaw table used while optimising
