# ipp sweep: `python -m ipp.sweep planner=ipp,coverage,random` runs every combination × `trials` trials.
# Groups: scene/ field/ prior/ sensor/ library/ planner/ protocol/ experiment/. Every paper parameter is an override.
defaults:
  - ipp_schema             # the typed schema (ipp.schema): every key's type and range
  - _self_
  - scene: cylinder
  - field: heat
  - prior: mgp
  - map: dense              # dense (F×F, paper) | lowrank (P = Φ C Φᵀ, large meshes): conf/map/, README "Large meshes"
  - sensor: camera
  - library: shell          # shell (any surface) | lattice (the scene's ring: the authors' 48 poses on the tank)
  - planner: ipp
  - protocol: paper         # paper (its text) | authors (their code): every difference, conf/protocol/
  - experiment: null
  - override hydra/launcher: workers  # joblib, n_jobs processes; or local | slurm | dask (conf/hydra/launcher/)
  - override hydra/hydra_logging: ipp  # Hydra's job listing into <sweep dir>/hydra.log, not the console
  - override hydra/job_logging: ipp    # jobs' INFO logs into their files; the console gets warnings

experiment_name: default   # the `experiment` column of the records; presets set it
trials: 30                 # trials per combination (paper: 30)
trial: 0                   # swept over range(0, trials)
seed: 0                    # trial i draws its field, prior and noise from SeedSequence([seed, i])
budget: 120.0              # flight-time budget in s (scene configs set the paper's)
results_dir: results       # one Parquet file per trial lands here
cache_dir: null            # scene precomputations; null = $IPP_CACHE_DIR or ~/.cache/ipp
n_jobs: 2                  # joblib worker processes (one BLAS thread each; hydra/launcher=workers)
rerun_stale: false         # true: rerun complete trials recorded by another code version (not hashed)
records:                   # what a trial keeps in _aux/ for the viewer (not hashed: changes no result)
  frames: all              # map frames (mean + variance, float32) per trial: all images | N evenly spaced in time
  frames_mb: 32            # at most this many MB of frames per trial (8 bytes per facet and frame): 100k facets -> 40

geodesic:                  # d_g of the mGP prior (ipp.geodesic; README "Geodesics at scale"), read by prior=mgp
  method: auto             # exact (MMP) | heat (potpourri3d, ~1 % mean error) | auto: exact up to 4000 facets, heat above
  facet_distance: centroid # centroid: the geodesic between facet centroids | vertex_paths (authors): via the
                           # facets' nearest vertices plus the legs from the facet centres (ipp.geodesic)

scene:                     # merged into the scene group's node; read by the sweep, not passed to the scene function
  facet_center: centroid   # centroid | incenter (authors): the point of a facet for range, noise, visibility, field

mission:                   # how the camera images (ipp.imaging); planners score the same images
  clock: continuous        # continuous: one clock, an image every 1/f s from t = 0 | per_trajectory (authors): each
                           # trajectory imaged from its own t = 0 (one extra image per replan, the start twice)
  yaw: trajectory          # trajectory: the trajectory's yaw at the image | best_per_image (authors): the best yaw there

metrics:
  trace: mapped            # Tr(P) over the mapped facets | all (authors): every facet, the unobservable bottom too

field:                     # merged into the field group's node; read by the sweep, not passed to the field function
  fixed: false             # true (authors): one field for every trial, drawn from the seed alone, not (seed, trial)

prior:                     # merged into the prior group's node; read by the sweep (ipp.learn), not passed to the prior
  learn: false             # true: re-estimate σ_f² and l in flight by maximum marginal likelihood (prior=mgp, map=dense)
  learn_every: 1           # re-estimate before every n-th replan (of any UAV), from the first on
  learn_variance: [0.01, 100.0]  # bounds of σ_f² (continuous)
  learn_lengthscale: [1.0, 15.0] # bounds of l in m: the grid l0·2^(k/learn_per_octave) within them
  learn_per_octave: 4      # grid values of l per doubling (each one repaired F×F once per scene, cached)

fleet:                     # issue 16: N UAVs sharing one map (ipp.fleet); size 1 is the paper's single UAV
  size: 1                  # UAVs, each with the whole budget, flying at the same time
  separation: 2.0          # m: no two UAVs closer at any sampled time (checked before flying, never violated)
  start: nearest           # nearest: side by side near UAV 0's start, `spacing` apart | spread: farthest-point
  spacing: 4.0             # m between start poses (start=nearest)
  starts: null             # [[x, y, z, yaw], ...] one per UAV: overrides the rule (e.g. per scene)
  retries: 2               # replans of a plan that breaks the separation (a repeated plan ends them); then the UAV
                           # waits only as long as the conflict lasts (ipp.fleet.WAIT_STEP steps), else hovers

# planners.NAME.KEY=...: a setting of one planner option (NAME: ipp, coverage, random, a plug-in's), applied only to
# that planner's trials, so one override composes with a sweep over planners; planners.all.KEY=...: every planner
# that has KEY (planners.all.max_range: ipp and random). priors.NAME.KEY / priors.all.KEY likewise. Both nodes come
# from the schema (ipp.schema.registry_schema: every option's settings, unset), not from this file; a trial records
# its planner's and prior's settings as planner.* / prior.*, not the registries (ipp.config.effective).

trajectory:                # §IV-D.1
  coefficients: 12         # k per segment
  derivative: 4            # 4 = min snap (paper); 2 = min acceleration (authors' code)
  time_rule: authors       # authors | ramp
  enforce_limits: true     # stretch times so sampled speed/acceleration respect v_max / a_max
  v_max: 4.0               # m/s
  a_max: 3.0               # m/s²
  yaw_rate_max_deg: 90.0   # °/s
  end_constraints:         # ipp.trajectory.EndConstraints (issue 27 row 5; the authors': up_to_snap, false, 0.01)
    fixed_derivatives: all # all: derivatives 1..k/2-1 are 0 at both ends | up_to_snap: 1..4, the 5th free
    yaw_rate_limit: true   # true: times floored at |Δψ|/yaw_rate_max, segments stretched to it | false: neither
    min_segment_time: 0.1  # s, every segment at least this long

hydra:
  mode: MULTIRUN
  job:
    chdir: false
  sweeper:
    params:
      trial: range(0,${trials})
  sweep:
    dir: ${results_dir}/_hydra/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  run:
    dir: ${results_dir}/_hydra/run_${now:%Y-%m-%d_%H-%M-%S}
  callbacks:
    progress:
      _target_: ipp.progress.SweepProgress
