# True noise of simulated unit imu1 (imucal simulate static, seed 101).
schema: imucal.noise/1
unit: imu1
source: {path: imu1.csv.gz, samples: 43200, rate_hz: 4.0, duration_s: 10799.75, simulator: imucal simulate
    static, seed: 101}
gyroscope:
  x:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
  y:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
  z:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
accelerometer:
  x:
    white_noise_density: 0.0014709974999999999
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
  y:
    white_noise_density: 0.0014709974999999999
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
  z:
    white_noise_density: 0.0029419949999999998
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: not simulated (no flicker process in the simulator)}
