# Valve command for the eight binary thruster valves of the floating platform.
#
# Contract: the platform applies the pattern for the current 100 ms control slot only. A valve
# driver closes every valve when no new command arrives before the slot ends (deadman), so a
# sender must publish one command per slot to keep valves open.

# Stamp: time the command was issued (sender clock); frame_id is unused (empty).
std_msgs/Header header

# One entry per valve, index 0..7 as numbered in the platform configuration.
# true opens that valve for the current 100 ms slot, false closes it.
bool[8] open
