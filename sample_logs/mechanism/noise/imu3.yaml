# True noise parameters of a simulated unit (imucal simulate pendulum).
schema: imucal.noise/1
unit: imu3
source: {simulated: imucal simulate pendulum (true parameters), rate_hz: 100.0, seed: 301}
gyroscope:
  x:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
  y:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
  z:
    white_noise_density: 0.000296705972839036
    bias_instability: null
    random_walk: 1.0e-05
    gauss_markov: {sigma: 0.00017453292519943296, tau_c: 200.0, beta: 0.005}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
accelerometer:
  x:
    white_noise_density: 0.0014709974999999999
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
  y:
    white_noise_density: 0.0014709974999999999
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
  z:
    white_noise_density: 0.0029419949999999998
    bias_instability: null
    random_walk: 2.0e-05
    gauss_markov: {sigma: 0.0196133, tau_c: 300.0, beta: 0.0033333333333333335}
    absent: {bias_instability: the simulated bias is a Gauss-Markov process}
