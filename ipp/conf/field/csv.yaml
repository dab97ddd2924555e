# An FEA export: field=csv field.path=temps.csv field.scale=0.001 (header x,y,z,value)
_target_: ipp.fields.from_csv
path: ???
scale: 1.0
normalized: true
max_distance: null      # m; null = 5 % of the mesh's bounding-box diagonal
