"""The paper's control stack: the planner and its trajectories, the followers (TVLQR, MPC)
behind the `FOLLOWERS` registry, and the modulators that turn thrust into valve pulses."""
