# Random SPD prior with the mGP prior's trace (§V-B), drawn per trial.
_target_: ipp.priors.spd
rng: null               # filled with the trial's prior stream
trace: null
dof: null
mean: 0.5
