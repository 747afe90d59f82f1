"""The transport registry holds import strings: zenoh is imported only when its transport
opens a link."""

import subprocess
import sys


def test_zenoh_is_imported_only_when_a_link_opens():
    probe = (
        "import sys; import hardware.env, hardware.deploy, hardware.commands; "
        "from hardware.link.transport import TRANSPORTS; "
        "print('zenoh' in sys.modules, TRANSPORTS['zenoh'])"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout.split() == ["False", "hardware.link.rmw_zenoh:RosLink"]
