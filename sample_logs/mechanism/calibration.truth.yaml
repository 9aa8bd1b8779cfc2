# True calibration of a simulated pendulum run (imucal simulate pendulum).
# calibrated = matrix @ (raw - bias) with bias = offset, matrix = inv(S);
# alignments: A_1n maps unit n's frame to its body's first unit's frame.
schema: imucal.calibration/1
units:
  imu0:
    accelerometer:
      bias: [-0.7921441692368809, 0.8026586317763708, -0.04314317657108019]
      matrix:
      - [1.0073594177572744, -0.0029011231272465746, -0.009583985893631772]
      - [0.0, 0.9661978742055279, -0.005669993666009011]
      - [0.0, 0.0, 0.9978611383624473]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: m/s^2
      calibrated_unit: m/s^2
    gyroscope:
      bias: [0.019857209025997934, -0.042896192353186424, 0.012896845989980218]
      matrix:
      - [1.014428807215365, -0.0073215315666588544, -0.009747802057686175]
      - [-0.003990528504296951, 0.9812478803956085, 0.0007010327467674851]
      - [-0.006669537418348721, -0.013262246734638924, 1.020432198940059]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: rad/s
      calibrated_unit: rad/s
  imu1:
    accelerometer:
      bias: [0.735613274011262, -0.4956632935636601, 0.15747401262874497]
      matrix:
      - [1.0137644044991658, 0.00017021684307614828, -0.005441014372999846]
      - [0.0, 1.03511046585939, 0.0028978540740452474]
      - [0.0, 0.0, 1.012965716330724]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: m/s^2
      calibrated_unit: m/s^2
    gyroscope:
      bias: [0.014460265660649084, 0.016738935398240378, -0.005125229327144901]
      matrix:
      - [1.0312978998858735, -0.00011550082562089789, -0.00888578259298966]
      - [0.018597377037997607, 1.0020771883694874, -0.014918837923661723]
      - [0.011263089662538292, 0.0019410878216397796, 0.994232493231359]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: rad/s
      calibrated_unit: rad/s
  imu2:
    accelerometer:
      bias: [0.23799082093500493, -0.46402567414780543, 0.08555152273250972]
      matrix:
      - [0.9917826907743457, 0.0009138689479599835, 0.011327450080611466]
      - [0.0, 1.0420818528376934, 0.001414366774924165]
      - [0.0, 0.0, 0.9921946179823412]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: m/s^2
      calibrated_unit: m/s^2
    gyroscope:
      bias: [0.011330979131844787, -0.01026626649573969, -0.03712941832952634]
      matrix:
      - [0.9844544753312994, -0.010943260063368092, 0.005608031188105909]
      - [0.021099252804884682, 0.9797522242967254, -0.0004643102013114146]
      - [-0.0013316826441385197, 0.0025700976731058748, 0.9976221052170715]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: rad/s
      calibrated_unit: rad/s
  imu3:
    accelerometer:
      bias: [-0.6992831120180293, -0.3012286984785281, -0.8269529074464389]
      matrix:
      - [0.9879838698245741, -0.002611053749580878, -0.006434310830294584]
      - [0.0, 1.0132445856926011, 0.005467939264943323]
      - [0.0, 0.0, 0.9907926649002173]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: m/s^2
      calibrated_unit: m/s^2
    gyroscope:
      bias: [-0.02360666665976503, 0.0011221673324075564, 0.005305073153533434]
      matrix:
      - [1.0013716082311506, -0.003667169679528998, 0.004342747831147728]
      - [0.0018897604003816652, 0.9838078193276047, -0.006569222175230735]
      - [0.009274629856354886, -0.0013213644528633662, 0.9975835994045165]
      equation: calibrated = matrix @ (raw - bias)
      raw_unit: rad/s
      calibrated_unit: rad/s
alignments:
- body: rod1
  reference: imu0
  unit: imu1
  matrix:
  - [-0.7747409259701308, -0.6252956915308254, 0.09371123614557036]
  - [-0.26264187690212304, 0.18344481720393058, -0.9472946973029809]
  - [0.575148452248873, -0.7585204659031969, -0.3063510415874615]
  euler_zyx_deg: [-161.27302917550466, -35.11002905945015, -111.99278395374995]
  equation: v_reference = matrix @ v_unit; matrix = Rz(z) @ Ry(y) @ Rx(x)
- body: rod2
  reference: imu2
  unit: imu3
  matrix:
  - [-0.4379544040879944, 0.34277694354808674, -0.8310835739633897]
  - [0.8537389095718315, -0.1310443228612917, -0.5039417225522463]
  - [-0.28164838757399163, -0.9302318809940117, -0.23525057568327717]
  euler_zyx_deg: [117.15709803758364, 16.358610290678577, -104.19222688654824]
  equation: v_reference = matrix @ v_unit; matrix = Rz(z) @ Ry(y) @ Rx(x)
truth: true
gravity_m_s2: 9.80665
simulation:
  kind: pendulum
  seed: 301
  sensors_from: [../multipos/rod1/truth.yaml, ../multipos/rod2/truth.yaml]
  note: truth bias = offset, matrix = inv(S) of raw = S @ (true + noise) + offset; the Gauss-Markov and
    random-walk bias drift comes on top
