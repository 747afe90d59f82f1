"""Flight logs: MCAP writing and reading, flight records from logs and simulated runs, and
the replay and identification runs on them."""
