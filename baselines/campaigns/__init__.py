"""Campaigns: grids of policies, levels, floors and platforms (and training sweeps) run as Ray
tasks, their episode table and their report."""
