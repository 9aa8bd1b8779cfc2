"""Multi-position calibration: static intervals, accelerometer and gyroscope
corrections, and the rotation A_mn between units on one body (``imucal align``)."""
