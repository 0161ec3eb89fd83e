# Default lunarmc study: the project's full models.
study:
  name: default
  description: Chang'e-3-style descent and Chang'e-5-style rendezvous phasing, full truth models
  seed: 20261214

paths:
  data_dir: ../shared/data

gravity:
  truth:
    file: "{data_dir}/LP165P.cof"
    degree: 50
    missing_file: builtin
  onboard:
    file: "{data_dir}/LP165P.cof"
    degree: 8
    missing_file: builtin

forces:
  # mascons / gravity_uncertainty: each Monte Carlo run adds a zero-mean anomaly to the truth
  # field (the basins' mass and position uncertainty, the coefficients' uncertainty); the
  # nominal truth is the field alone
  truth: {earth: true, sun: true, jupiter: true, srp: true, earth_shadow: true,
          relativity: true, tide: true, drag: true, mascons: true, gravity_uncertainty: true,
          rotation: de421}
  onboard: {earth: true, sun: false, jupiter: false, srp: false, earth_shadow: false,
            relativity: false, tide: false, drag: false, mascons: false, rotation: de421}

propagate:
  epoch_utc: "2013-12-14T12:00:00Z"
  initial: {type: circular, height_km: 200.0, inclination_deg: 45.0, raan_deg: 0.0, u_deg: 0.0}
  duration_s: 180000.0
  method: rk4
  dt_s: 10.0

montecarlo:
  chunks: 4
  confidence: 0.95
  success_probability: 0.99
  scenarios:
    # 1000 dispersed descents, full truth models, perfect navigation (numba fast path)
    - {name: descent_dispersed, mission: descent, runs: 1000, sampler: random, navigation: perfect, chunks: 4}
    # 100 descents with the onboard filter in the loop
    - {name: descent_filter, mission: descent, runs: 100, sampler: random, navigation: filter, chunks: 2}
    # variance-based ranking (Saltelli design, first-order and total Sobol' indices)
    - {name: descent_sobol, mission: descent, sampler: saltelli, saltelli_n_base: 128, navigation: perfect, chunks: 4}
    # one-at-a-time: each source at +/- 3 sigma, each model mismatch alone
    - {name: descent_oat, mission: descent, sampler: oat, oat_k_sigma: 3.0, navigation: perfect, chunks: 2}
    # 200 rendezvous with orbit determination and re-planning of maneuvers 2-4
    - {name: rendezvous_replan, mission: rendezvous, runs: 200, sampler: random, navigation: filter, chunks: 4}
    - {name: rendezvous_oat, mission: rendezvous, sampler: oat, oat_k_sigma: 3.0, navigation: perfect, chunks: 2}
