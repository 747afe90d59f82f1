"""The lab link: its configuration (plain data), the zenoh session's options, the transport
seam with its registry, rmw_zenoh's conventions, the messages, the clocks, test certificates."""
