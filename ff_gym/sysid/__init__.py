"""The model held against flight logs: replaying a logged run through the model, and
identifying the body, its valves and the floor from logs."""
