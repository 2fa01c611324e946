"""The autopilot's MAVLink node, cut in pieces (docs/architecture.md, "The SITL processes").

- :mod:`.node`: ``AutopilotNode`` (composition, run loop, events, status, telemetry streams) and the CLI;
- :mod:`.hil_link`: the plant link (lockstep HIL_SENSOR -> HIL_ACTUATOR_CONTROLS);
- :mod:`.gcs_links`: the GCS and API links, routing to handlers, replies and broadcasts;
- :mod:`.commands`: one function per MAV_CMD (``CommandContext`` -> ``CommandOutcome``);
- :mod:`.params_protocol`, :mod:`.mission_protocol`: the parameter and mission microservices;
- :mod:`.offboard_input`: SET_POSITION_TARGET_* into the commander's offboard setpoints;
- :mod:`.telemetry`: one builder per outgoing message, per-link streams.
"""
