# Geodesic Matérn 3/2 (Eq. 1), the authors' hyperparameters exp(0.3)², exp(1.3): the exact decimals of
# ipp.priors.VARIANCE / LENGTHSCALE (they are part of the prior's cache key; tests/test_defaults.py checks).
_target_: ipp.priors.mgp
variance: 1.822118800390509
lengthscale: 3.6692966676192444
mean: 0.5
geodesic_method: ${oc.select:geodesic.method,auto}  # d_g: exact (MMP) | heat | auto (exact up to 4000 facets, heat above)
