"""The SITL pair for tests: see trisitl/testing.py."""

from trisitl.testing import SitlPair, free_instance, free_udp_port, ports_free  # noqa: F401  (re-exported)
