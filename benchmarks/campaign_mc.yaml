# Monte Carlo spec of benchmarks/bench_campaign.py (and the example of docs/campaign.md)
params: ../config/reference.yaml
flights: 200
seed: 2026
duration: 10.0
case: '3'
truth:
  x_cg: {normal: [0.005, 0.003]}
  y_cg: {normal: [0.003, 0.003]}
  dtheta1: {normal: [0.0, 0.01]}
  dphi1: {normal: [0.0, 0.01]}
thrust_error: 0.02
divert_jitter: 0.0005
acs_jitter: 0.0005
vibration: {uniform: [0.5, 1.5]}
iru_lag: {uniform: [0.0015, 0.0025]}
