# Issue 28 item 2: Monte Carlo tree search over the library graph (ipp.planners.mcts), a non-myopic rival.
_target_: ipp.planners.mcts.MCTSPlanner
waypoints: 4            # flown, start included (as ipp and random)
horizon: 4              # library viewpoints per branch (>= 3 and >= waypoints - 1)
rollouts: 300           # UCT iterations per replan (one joint fast gain each)
exploration: 0.7        # UCT constant c on rewards normalised by the best so far
max_range: 16.0         # m, a node's children (planners.all.max_range: one override for ipp, random and mcts)
revisit_current: false  # the pose the UAV is at is a child too (planners.all.revisit_current)
greedy_time: nfabian    # a segment's TIME, as ipp's greedy: nfabian | authors
