"""The hardware env (ROS 2 over zenoh), the platform emulator and the deploy runner.

``gym.make("hardware:FloatingPlatformHardware-v0", link_config="lab.toml")`` imports this
package and makes `hardware.env.HardwareFloatingPlatformEnv` (goal task, 150 s limit), the
same spaces and info as ``FloatingPlatform-v0``. Modules: `config` (link TOML), `messages`
(ROS 2 types, CDR), `link` (the transport seam; zenoh with rmw_zenoh's conventions),
`mcap_log`, `plant` (the platform behind the link), `env`, `emulator`, `deploy`, `cli`
(``ff-gym emulate`` and ``ff-gym deploy``). Needs the ``hardware`` extra.
"""

from gymnasium.envs.registration import register

register(
    id="FloatingPlatformHardware-v0",
    entry_point="hardware.env:HardwareFloatingPlatformEnv",
    kwargs={"task": "goal"},
)
