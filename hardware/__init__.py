"""The floating platform on real hardware: the hardware env over the lab's ROS 2 link, the
platform emulator, and the deploy, excite and identification runs (the ``hardware`` extra).

``gym.make("hardware:FloatingPlatformHardware-v0", link_config="lab.toml")`` imports this
package and makes `hardware.env.HardwareFloatingPlatformEnv` (goal task, 150 s limit), the
same spaces and info as ``FloatingPlatform-v0``. Folders: `hardware.link` (the lab link),
`hardware.logs` (flight logs), `hardware.commands` (the ``ff-gym`` hardware commands).
"""

from gymnasium.envs.registration import register

register(
    id="FloatingPlatformHardware-v0",
    entry_point="hardware.env:HardwareFloatingPlatformEnv",
    kwargs={"task": "goal"},
)
