"""Motion planning: the references and the jerk-limited shaping between a setpoint and the controller
(PX4's lib/motion_planning and its flight tasks' smoothing)."""
