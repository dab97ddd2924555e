# @package _global_
# The paper's protocol (its text): the default. Every key here is a switch: authors.yaml sets the same keys to
# what the authors' published code ran (hai-zhu/mGP_planner); one key at a time
# is an override (`protocol=authors mission.clock=continuous`). ipp.protocol.switches() reads the two files.
# Keep the two files' keys equal, and these values equal to the defaults of the groups and config.yaml
# The library group is switched by authors.yaml's `override /library: lattice` (so `library=lattice` on the command
# line still wins here); ipp.protocol.leaves reads it as library.kind.
# (tests/test_protocol.py: `~protocol` composes to the same configuration).
sensor:
  noise_sim: paper          # simulated noise std = √(a(1 − e^(−bd))) (§IV-C)
mission:
  clock: continuous         # one camera clock over the mission
  yaw: trajectory           # images take the trajectory's yaw
trajectory:
  derivative: 4             # minimum snap (§IV-D.1)
  enforce_limits: true      # segment times stretched to respect v_max / a_max
  end_constraints:
    fixed_derivatives: all        # all: derivatives 1-5 are 0 at both ends
    yaw_rate_limit: true          # times floored at |Δψ|/yaw_rate_max, stretched to it
    min_segment_time: 0.1         # s, the shortest segment
planners:
  all:
    max_range: 16.0           # m, greedy / random candidates
    revisit_current: false    # the pose the UAV is at is no greedy / random candidate
  ipp:
    greedy_time: nfabian      # Alg. 1 TIME = max(segment time, 1/f)
    flown: best_seen          # the best CMA-ES candidate ever seen, if it beats the greedy plan
    objective_period_floor: false           # gain / T
    objective_collision: paper              # -100 per 0.25 m sample below the radius, box and ground obstacles
    objective_max_images: null              # no limit on the images
    objective_outside_box: collision        # leaving the box is a collision
    objective_past_budget: dropped          # images after the budget dropped
    objective_gain_facets: mapped           # the gain over mapped facets
  coverage:
    viewpoints: budgeted      # coverage: the floor(B·f) viewpoints imaging the most area (measured best)
priors:
  spd:
    method: wishart       # prior=spd: Wishart G Gᵀ
metrics:
  trace: mapped             # Tr(P) over the mapped facets
field:
  fixed: false              # a field per trial
scene:
  facet_center: centroid              # the centroid stands for a facet (range, noise, visibility, field)
geodesic:
  facet_distance: centroid            # exact geodesic between facet centroids
