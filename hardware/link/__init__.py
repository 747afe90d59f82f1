"""The lab link: its configuration, the zenoh session (TLS, access control), the transport
seam with rmw_zenoh conventions, the messages and the clocks."""
