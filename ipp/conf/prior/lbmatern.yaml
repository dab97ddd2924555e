# Intrinsic Matérn from Laplace-Beltrami eigenpairs (Borovitskiy et al. 2020).
_target_: ipp.priors.lbmatern
variance: 1.822118800390509
lengthscale: 3.6692966676192444
nu: 1.5
eigenpairs: 500
mean: 0.5
