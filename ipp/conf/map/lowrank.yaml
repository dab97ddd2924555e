# P = Φ C Φᵀ in a K-dimensional basis (ipp.map.lowrank): nothing F×F, for meshes of 100k+ facets
# (docs/tutorials/large-meshes.md). Basis: Laplace–Beltrami eigenpairs (prior=lbmatern, exact in it), Nyström on geodesic
# landmarks (prior=mgp), or the top eigenvectors of a dense prior that fits (every other prior).
_target_: ipp.map.MapSettings
kind: lowrank
rank: null              # K; null = the rule of ipp.map.lowrank.rank_rule (scene area, prior length scale), lbmatern: >= its eigenpairs; >= F exact
tolerance: 0.001        # the rule's spectral cut S(λ_cut) / S(0) of the Matérn spectral density
planning: proxy         # proxy: the objective scores a patch proxy (ipp.map.proxy) | full: every facet (paper)
patches: 2000           # map.planning=proxy: facets clustered into at most this many patches
