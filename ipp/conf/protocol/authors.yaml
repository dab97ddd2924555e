# @package _global_
# The authors' protocol: what their published MATLAB code ran, where it differs from the paper's text (their
# code, hai-zhu/mGP_planner, drew the paper's figures). The same keys as paper.yaml.
# Analysis options that are not part of a trial: `python -m analysis.figures --level 0.9 --step 5` (90 % bands,
# tinv(0.95); zero-order hold on a 5 s grid). The airliner's Euclidean Matérn prior is `prior=matern_euclidean`
# and its start `scene.start=[...]`: a scene's own settings, not switched here.
defaults:
  - override /library: lattice   # the scene's ring lattice (tank: 48 poses, r 10 m, 8 azimuths × heights 4:4:24)
sensor:
  noise_sim: authors        # simulated std = the variance a(1 − e^(−bd)) (R = the variance in both)
mission:
  clock: per_trajectory     # each trajectory imaged from its own t = 0: +1 image per replan, the start twice
  yaw: best_per_image       # the best yaw recomputed at every image
trajectory:
  derivative: 2             # minimum acceleration
  enforce_limits: false     # Nfabian times, no limit check
  end_constraints:
    fixed_derivatives: up_to_snap # 1-4 are 0, the 5th free (plan_path_waypoints)
    yaw_rate_limit: false         # no yaw term in the times
    min_segment_time: 0.01        # s, the shortest segment
planners:
  all:
    max_range: 12.0           # m (the Fig. 4 script's commit; 16 later)
    revisit_current: true     # the pose the UAV is at is a candidate (distance 0 is in line of sight)
  ipp:
    greedy_time: authors      # TIME = max(d / v_max, 5 s)
    flown: last_generation    # CMA-ES's result (best of its last generation), always
    objective_period_floor: true            # -gain / max(T, 5 s)
    objective_collision: authors            # +10 per 1 s sample, nearest mesh-only ESDF node <= 0.6 m
    objective_max_images: 10                # more than 10 images: +inf (here the worst score)
    objective_outside_box: score_100        # an image outside the box: obj = 100
    objective_past_budget: counted          # images past the budget still counted
    objective_gain_facets: authors          # CMA-ES: mean >= 0 facets; greedy: all facets
  coverage:
    viewpoints: ring          # coverage: the 32-pose ring (r 10 m, heights 6/12/18/24), spiral order
priors:
  spd:
    method: authors       # prior=spd: (U + Uᵀ)/2 + n·I, U uniform, scaled to the mGP trace
metrics:
  trace: all                # Tr(P) over all facets, the unobservable bottom included
field:
  fixed: true               # one field for all trials
scene:
  facet_center: incenter              # MATLAB incenter(TR): range, noise, visibility, field
geodesic:
  facet_distance: vertex_paths        # nearest vertex pair by g, + legs from the facet centres
