# TCMA 3-DoF pendulum trial 4 (ComputationalBiomechanicsLab/Tightly-Coupled-Motion-capture-Algorithm-TCMA @ 0d1d2f0554d605141e4e5b52c0db7ff507dc7e85), converted to SPEC files.
# Reference frame n: the static (base) body frame of Pendulum.osim, posed by its markers; gravity = mocap -Z. Unit frames: aligned. IMU registration: data; vectors: perturbed (model + N(0, 0.025 m)).
# Reference: joint angles from optical markers (run/markers_ik.csv). Initial rest 0.27 s.
schema: imucal.mechanism/1
gravity: [0.11815497184854712, -9.80745236994957, 0.18978254344938025]
bodies:
  upper:
    units: [upper_imu]
  middle:
    units: [middle_imu]
  lower:
    units: [lower_imu]
joints:
  j1:
    type: revolute
    parent: ground
    child: upper
    axis: [0.06469347045594141, 0.012471020373334087, 0.9978272538526968]
    vectors:
      upper_imu: [0.009805878241187067, 0.25588194686676424, 0.037871165924689865]
  j2:
    type: revolute
    parent: upper
    child: middle
    axis: [0.05585694864092956, 0.002135537299257282, 0.9984364981154129]
    vectors:
      upper_imu: [0.052705931176746434, -0.3013794096059629, -0.0011210014650791834]
      middle_imu: [-0.017718341264739892, 0.2604650813389352, -0.07883823909885983]
  j3:
    type: revolute
    parent: middle
    child: lower
    axis: [0.03959356304349508, -7.18824864341091e-05, 0.9992158648652588]
    vectors:
      middle_imu: [0.0070609451710588935, -0.2579983336484375, 0.00855082939046414]
      lower_imu: [0.009596220359798355, 0.10145908558254368, -0.06810533807842853]
logs:
  upper_imu: run/upper_imu.csv.gz
  middle_imu: run/middle_imu.csv.gz
  lower_imu: run/lower_imu.csv.gz
reference: run/markers_ik.csv.gz
