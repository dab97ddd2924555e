# Random SPD prior with the mGP prior's trace (§V-B), drawn per trial.
_target_: ipp.priors.spd
trace: null             # null = the trace of the scene's mGP prior with the hyperparameters below
dof: null               # Wishart degrees of freedom; null = the number of facets (must be null for authors)
method: wishart         # wishart = G Gᵀ (ours); authors = (U + Uᵀ)/2 + n·I, U uniform (their code)
variance: 1.822118800390509   # of that mGP prior (as conf/prior/mgp.yaml): set both to compare like with like
lengthscale: 3.6692966676192444
mean: 0.5
geodesic_method: ${oc.select:geodesic.method,auto}  # d_g of the mGP prior whose trace is matched
