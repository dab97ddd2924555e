# Geodesic Matérn 3/2 (Eq. 1), the authors' hyperparameters exp(0.3)², exp(1.3).
_target_: ipp.priors.mgp
variance: 1.8221188
lengthscale: 3.6692967
mean: 0.5
