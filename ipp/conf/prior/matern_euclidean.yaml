# Matérn 3/2 on straight-line distances between facet centres: what the authors ran for the 747 (no
# geodesic run exists); the hyperparameters and mean of conf/prior/mgp.yaml. PSD by construction.
_target_: ipp.priors.matern_euclidean
variance: 1.822118800390509
lengthscale: 3.6692966676192444
mean: 0.5
