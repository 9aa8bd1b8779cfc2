# Simulated 2-DoF pendulum (seed 301); joint vectors carry an initial error of 0.025 m (1 sigma per component).
# The true vectors are in truth.yaml.
schema: imucal.mechanism/1
gravity: [0.0, -9.80665, 0.0]
bodies:
  rod1:
    units: [imu0, imu1]
    offsets:
      imu1: [0.0, -0.5, 0.0]
  rod2:
    units: [imu2, imu3]
    offsets:
      imu3: [0.0, -0.5, 0.0]
joints:
  base:
    type: revolute
    parent: ground
    child: rod1
    axis: [0.0, 0.0, 1.0]
    vectors:
      imu0: [0.001998, 0.138798, 0.02036]
      imu1: [-0.194019, 0.087242, -0.559133]
  elbow:
    type: revolute
    parent: rod1
    child: rod2
    axis: [0.0, 0.0, 1.0]
    vectors:
      imu0: [-0.010308, -0.653314, -0.023383]
      imu1: [0.076877, -0.003723, 0.154032]
      imu2: [0.001291, 0.189703, 0.006344]
      imu3: [0.527021, -0.082872, -0.343803]
logs: {imu0: run/imu0.csv.gz, imu1: run/imu1.csv.gz, imu2: run/imu2.csv.gz, imu3: run/imu3.csv.gz}
reference: run/encoders.csv.gz
noise: noise/
calibration: calibration.truth.yaml
