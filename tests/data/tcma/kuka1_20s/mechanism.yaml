# TCMA KUKA iiwa trial 1 (ComputationalBiomechanicsLab/Tightly-Coupled-Motion-capture-Algorithm-TCMA @ 0d1d2f0554d605141e4e5b52c0db7ff507dc7e85), converted to SPEC files.
# Reference frame n: the osim ground frame (Y up). Unit frames: aligned (data rotated so that each unit frame equals n at the initial pose).
# IMU registration: data; vectors: perturbed (model + N(0, 0.025 m) per component).
# Joint q7 (link_6 -> link_7) is left out: link_7 carries no IMU.
schema: imucal.mechanism/1
gravity: [-0.0443673447437925, -9.807559347233374, -0.2142689646581665]
bodies:
  link_1:
    units: [imu1]
  link_2:
    units: [imu2]
  link_3:
    units: [imu3]
  link_4:
    units: [imu4]
  link_5:
    units: [imu5]
  link_6:
    units: [imu6]
joints:
  q1:
    type: revolute
    parent: ground
    child: link_1
    axis: [5.551115123125783e-17, 1.0, 4.896583138958022e-12]
    vectors:
      imu1: [0.12592593489182438, -0.12350558395870684, 0.00044345231974365733]
  q2:
    type: revolute
    parent: link_1
    child: link_2
    axis: [0.9998448839123195, -3.6732050171140696e-06, -0.017612725537730446]
    vectors:
      imu1: [0.08470739930009573, 0.06858785912059201, 0.0033418897251896]
      imu2: [-0.13249796370401257, -0.0536335771701954, 0.017379364182199875]
  q3:
    type: revolute
    parent: link_2
    child: link_3
    axis: [0.0013080344433960484, 0.9972383918577242, 0.07425549710906432]
    vectors:
      imu2: [-0.11144536191708296, 0.14196908854649226, 0.03752651974988566]
      imu3: [-0.14089375127471332, -0.12924993998768186, -0.004336992786396345]
  q4:
    type: revolute
    parent: link_3
    child: link_4
    axis: [-0.9986869198533538, -0.0025037782116958695, 0.05116802916359632]
    vectors:
      imu3: [-0.1072627172395607, 0.06529115585215359, 0.014513115707198121]
      imu4: [0.08440077932841074, -0.08156243998058842, -0.01574888274260822]
  q5:
    type: revolute
    parent: link_4
    child: link_5
    axis: [-0.0002475145908650957, 0.9990322756010074, 0.043982394705143285]
    vectors:
      imu4: [0.09700566983056846, 0.1670157373411184, 0.018452012984860277]
      imu5: [0.027845932677984325, -0.22733180796569818, -0.030507444246404673]
  q6:
    type: revolute
    parent: link_5
    child: link_6
    axis: [0.9864917766821488, 0.007445048409806694, -0.1636415161035606]
    vectors:
      imu5: [0.02514315580063666, 0.014598593298889552, -0.002415408454402003]
      imu6: [-0.09650923291183633, -0.019512307691155303, 0.02347532780097173]
logs:
  imu1: run/imu1.csv.gz
  imu2: run/imu2.csv.gz
  imu3: run/imu3.csv.gz
  imu4: run/imu4.csv.gz
  imu5: run/imu5.csv.gz
  imu6: run/imu6.csv.gz
reference: run/encoders.csv.gz
