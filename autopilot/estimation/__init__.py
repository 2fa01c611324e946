"""Estimation: the estimator interface, ground truth, the EKF and the barometer calibration."""
