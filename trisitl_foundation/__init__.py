"""Foundations both processes and the ground-station scripts share.

The airframe description, vector and rotation helpers, geodesy, the Earth's
magnetic field, the HIL wire contract between plant and autopilot, the UDP
pymavlink endpoint, PX4's mode numbers, the run presets and the paper's
waypoint table. Nothing here imports ``autopilot``, ``sitl_plant``,
``gcs_scripts`` or the applications in ``trisitl`` (tests/test_layers.py).
"""

VERSION = "0.1.0"
