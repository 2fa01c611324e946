"""Control: the paper's position and attitude controllers, the Command Signal Resolver (allocation),
the flight envelope, command limits, the gain check and the actuator outputs (pure math)."""
