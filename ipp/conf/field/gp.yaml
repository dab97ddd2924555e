# A draw from the mesh GP itself (issue 16): field=gp field.lengthscale=1.83 makes a prior of another length
# scale mis-specified. Not normalised by default: an exact draw of the prior family (σ_f², l, mean known).
_target_: ipp.fields.gp
lengthscale: null       # m; null = the prior's default ipp.priors.LENGTHSCALE (3.67 m)
variance: null          # σ_f²; null = ipp.priors.VARIANCE (1.82)
mean: null              # null = ipp.priors.MEAN (0.5)
kernel: mgp             # mgp (geodesic Matérn 3/2, repaired) | lbmatern (Laplace-Beltrami Matérn)
normalized: false       # true: min-max to [0, 1] like the other fields (σ_f² then no longer describes it)
cache: null             # the prior cache the covariance comes from: the sweep passes cache_dir (not hashed)
geodesic_method: ${oc.select:geodesic.method,auto}  # d_g of kernel=mgp (as prior=mgp); lbmatern uses none
