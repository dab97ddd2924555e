# A shell in the sun on cool ground: broad gradients like a real thermal study (sun-facing side warm,
# cold base, a few sources); normalised mean ≈ 0.56, sd ≈ 0.24 on the tank (SolidWorks tank: 0.53, 0.22).
_target_: ipp.fields.thermal
sun: 1.0                # absorbed direct flux on a facet facing the sun
sun_elevation_min: 20.0 # degrees above the horizon; seeded uniform in [min, max], azimuth uniform
sun_elevation_max: 70.0
diffuse: 0.5            # sky flux on every facet
ground_cooling: 1.0     # extra loss at the lowest point, decaying with height
base_height: 1.0        # m, e-folding height of the ground cooling
sources: 3
source_strength: 1.0    # spot strengths uniform in [0.5, 1] x this
source_width: 2.0       # m
conductivity: 1.0
convection: 0.08        # decay length sqrt(conductivity / convection) ≈ 3.5 m
normalized: true
