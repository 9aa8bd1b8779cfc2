"""imucal: characterise, calibrate and track MEMS inertial sensors on mechanisms.

The library is organised by what each module holds:

- :mod:`imucal.io` — IMU logs (EuRoC CSV, csv.gz, Parquet, ROS bags) and schema'd YAML.
- :mod:`imucal.noise` — Allan deviation, IEEE-952 noise terms, Gauss-Markov fits.
- :mod:`imucal.calibration` — static intervals, accelerometer/gyroscope calibration, A_mn.
- :mod:`imucal.kinematics` — rotations and the mechanism model.
- :mod:`imucal.estimation` — the joint-constrained EKF of Žumer, Slavič, Boltežar (2014).
- :mod:`imucal.simulate` — sensors and mechanisms with known truth.

The library never imports click; the command line lives in the top-level ``commands``
package.
"""

__version__ = "0.1.0"
