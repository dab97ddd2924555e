# Intrinsic Matérn from Laplace-Beltrami eigenpairs (Borovitskiy et al. 2020).
_target_: ipp.priors.lbmatern
variance: 1.8221188
lengthscale: 3.6692967
nu: 1.5
eigenpairs: 500
mean: 0.5
