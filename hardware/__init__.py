"""The hardware env (ROS 2 over zenoh), the platform emulator and the deploy runner.

Not built yet: this is issue 4 of the tracker. Nothing here is importable beyond this package.
"""
