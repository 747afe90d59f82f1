# Liveness signal of a link endpoint (controller or platform side), published periodically.
#
# Contract: a receiver treats the sender as gone when heartbeats stop or the sequence stops
# increasing, and then fails safe (valves closed, zero wheel torque).

# state: the sender is running normally and its commands are to be executed.
uint8 STATE_OK=0
# state: the sender runs but its commands must not actuate hardware (valves stay closed).
uint8 STATE_DRY_RUN=1
# state: the sender is shutting down; receivers fail safe now rather than at the timeout.
uint8 STATE_STOPPING=2

# Stamp: time the heartbeat was sent (sender clock); frame_id is unused (empty).
std_msgs/Header header

# Counts up by one per heartbeat from 0 at sender start (wraps at 2^32).
uint32 sequence

# One of the STATE_* constants above.
uint8 state
