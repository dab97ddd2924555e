# The housing's temperature export (field.csv, header x,y,z,value; made by make_part.py): field=part_heat.
# One field for all trials, like an FEA result; the path is relative to the folder the sweep runs in.
_target_: ipp.fields.from_csv
path: field.csv
scale: 1.0
normalized: true        # min-max to [0, 1], the prior's scale
max_distance: null      # m; null = 5 % of the mesh's bounding-box diagonal
