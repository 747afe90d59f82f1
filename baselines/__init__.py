"""The paper's classical stack (planner, TVLQR, Sigma-Delta modulator, reference policy).

Also the MPC follower (`followers`), the policy seam and its loader (`policies`), the
episode runner (`episode`), the paper's experiments, RL training and the `ff-gym` CLI.
"""
