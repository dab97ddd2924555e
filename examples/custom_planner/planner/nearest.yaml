# A planner from this folder (nearest_unseen.py), composed next to planner=ipp,coverage,random by
# `ipp sweep --plugins THIS_FOLDER planner=nearest`. _target_ names the class; the other keys are its settings.
_target_: nearest_unseen.NearestUnseenPlanner
waypoints: 4            # N, the start included
max_range: 16.0         # m: hops to library viewpoints within this distance (and in line of sight)
min_unseen: 1           # a viewpoint counts when its view holds at least this many unobserved facets
