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
planners:
  all:
    max_range: 12.0           # m (the Fig. 4 script's commit; 16 later)
  ipp:
    greedy_time: authors      # TIME = max(d / v_max, 5 s)
  coverage:
    viewpoints: ring          # coverage: the 32-pose ring (r 10 m, heights 6/12/18/24), spiral order
priors:
  spd:
    method: authors       # prior=spd: (U + Uᵀ)/2 + n·I, U uniform, scaled to the mGP trace
metrics:
  trace: all                # Tr(P) over all facets, the unobservable bottom included
field:
  fixed: true               # one field for all trials
