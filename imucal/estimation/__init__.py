"""Estimation: the joint-constrained EKF (state layout, process, observations, filter)."""
