# Tiny study of the analytic toy missions: exercises the Monte Carlo machinery end to end.
study: {name: toy, seed: 7, missions: []}
gravity: {truth: {file: null}, onboard: {file: null}}
# The study's own models (the workflow no longer merges default.yaml under it): built-in degree-8
# field, SRP off in the truth. With SRP on, verify's DOP853-vs-solve_ivp check differs by
# 0.4-0.6 m at degree 8 (both integrators step across the penumbrae), beyond its 0.2 m tolerance.
forces: {truth: {srp: false}}
montecarlo:
  chunks: 3
  scenarios:
    - {name: ishigami_mc, mission: ishigami, runs: 400, sampler: random}
    - {name: ishigami_saltelli, mission: ishigami, sampler: saltelli, saltelli_n_base: 256}
    - {name: linear_oat, mission: linear, sampler: oat, oat_k_sigma: 3.0}
    - {name: linear_mc, mission: linear, runs: 60, sampler: lhs, chunks: 2}
# The force-model ranking by omission of the rendezvous (built-in degree-8 field, coarse replay
# steps): exercises the omission rule, its rows in ranking.csv and the report's force-model section.
omission: {missions: [rendezvous], rendezvous_step_s: 30.0}
