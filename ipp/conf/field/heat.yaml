# Steady heat conduction from seeded sources (stand-in for the paper's SolidWorks study).
_target_: ipp.fields.heat
sources: 3
source_width: 2.0       # m
conductivity: 1.0
convection: 0.05        # decay length sqrt(conductivity / convection) ≈ 4.5 m
normalized: true
