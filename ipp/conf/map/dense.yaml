# The paper's map: an F×F covariance (ipp.map.dense), exact, up to ipp.map.dense.MAX_FACETS = 20,000 facets.
_target_: ipp.map.MapSettings
kind: dense
