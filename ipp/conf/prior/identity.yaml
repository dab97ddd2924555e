# Uncorrelated prior with the mGP prior's trace (§V-B).
_target_: ipp.priors.identity
trace: null             # null = the scene's mGP trace
mean: 0.5
