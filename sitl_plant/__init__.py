"""The plant simulator: tri-rotor physics (``dynamics``), actuators and sensors.

The physics and sensor modules are pure; the MAVLink/UDP process (``bridge``)
is a thin shell around them. Nothing here imports :mod:`autopilot`.
"""
