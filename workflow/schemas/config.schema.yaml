# The one schema for lunarmc study configs (used by Snakemake `validate` and the CLI).
# Every object forbids unknown keys so that a typo is an error naming its dotted path.
$schema: "https://json-schema.org/draft/2020-12/schema"
title: lunarmc study configuration
type: object
additionalProperties: false
$defs:
  gravity_model:
    type: object
    additionalProperties: false
    default: {}
    properties:
      file:
        description: coefficient file (GMAT .cof, PDS SHADR .tab/.sha, or n m C S table); null = built-in low-degree field. May use {data_dir}.
        type: [string, "null"]
        default: null
      format:
        type: string
        enum: [auto, gmat_cof, shadr, nmcs]
        default: auto
      degree:
        description: truncation degree (and order) used; 0 = point mass
        type: integer
        minimum: 0
        default: 8
      gm_m3ps2:
        description: GM override (required for files without a header, e.g. GL0660B)
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
      r_ref_m:
        description: reference radius override (required for files without a header)
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
      missing_file:
        description: what to do when `file` does not exist - error, or fall back to the built-in field (reported in outputs)
        type: string
        enum: [error, builtin]
        default: builtin
  force_switches:
    type: object
    additionalProperties: false
    default: {}
    properties:
      earth: {type: boolean, default: true}
      sun: {type: boolean, default: true}
      jupiter: {type: boolean, default: true}
      srp: {type: boolean, default: true}
      earth_shadow: {type: boolean, default: true}
      relativity: {type: boolean, default: false}
      tide: {type: boolean, default: false}
      drag: {type: boolean, default: false}
      mascons:
        description: "truth only: each Monte Carlo run adds the dispersion of the basin point mascons fitted to the truth field (gravity.mascons; sources mascon_mass_scale, mascon_position) as a zero-mean anomaly; the nominal model is the field alone. Must be false onboard."
        type: boolean
        default: false
      gravity_uncertainty:
        description: "truth only: each Monte Carlo run adds a zero-mean perturbation of the truth field's coefficients (source gravity_coefficients: the file's sigmas, or a Kaula degree-variance model); the nominal model is the field alone. Must be false onboard."
        type: boolean
        default: false
      rotation:
        description: Moon orientation - de421 librations, uniform rotation about MCI z, or none (inertial)
        type: string
        enum: [de421, uniform, none]
        default: de421
  mission_sources:
    type: object
    additionalProperties: false
    default: {}
    properties:
      error_sources:
        description: the mission's error sources (null = the spec defaults built into lunarmc.mc.dispersions)
        type: [array, "null"]
        default: null
        items:
          type: object
          required: [name]
      error_source_overrides:
        description: "source name -> fields merged onto that source, e.g. {thrust_bias: {params: {sigma: 0.005}}}"
        type: object
        default: {}
        additionalProperties: {type: object}
  u_range:
    type: array
    items: {type: number, minimum: 0, maximum: 360}
    minItems: 2
    maxItems: 2
  linear_coefficients:
    description: input column -> coefficient, merged onto the linear toy's defaults
    type: object
    additionalProperties: false
    properties:
      a: {type: number}
      b.u_mps: {type: number}
      b.v_mps: {type: number}
      c: {type: number}
  vec3:
    type: array
    items: {type: number}
    minItems: 3
    maxItems: 3
properties:
  study:
    type: object
    additionalProperties: false
    default: {}
    properties:
      name:
        description: "folder name of the study under paths.results_dir: letters, digits, '_', '-' and '.', not starting with '.' (no '..', no '/')"
        type: string
        pattern: "^[A-Za-z0-9_-][A-Za-z0-9_.-]*$"
        default: default
      description: {type: string, default: ""}
      missions:
        description: which missions' nominal stages (terrain, nominal descent, rendezvous plan and map, their recordings) the workflow runs
        type: array
        items: {type: string, enum: [descent, rendezvous]}
        uniqueItems: true
        default: [descent, rendezvous]
      seed:
        description: base seed of every random stream of the study
        type: integer
        minimum: 0
        default: 20261214
  paths:
    type: object
    additionalProperties: false
    default: {}
    properties:
      data_dir:
        description: folder of real data files ({data_dir} in paths); env LUNARMC_DATA_DIR overrides
        type: string
        default: ../shared/data
      results_dir:
        type: string
        default: results
  constants:
    type: object
    additionalProperties: false
    default: {}
    properties:
      gm_moon_m3ps2: {type: number, exclusiveMinimum: 0, default: 4.902800066e+12}
      r_moon_sphere_m: {type: number, exclusiveMinimum: 0, default: 1737400.0}
      gm_earth_m3ps2: {type: number, exclusiveMinimum: 0, default: 3.986004418e+14}
      gm_sun_m3ps2: {type: number, exclusiveMinimum: 0, default: 1.32712440018e+20}
      gm_jupiter_m3ps2: {type: number, exclusiveMinimum: 0, default: 1.26712764e+17}
      c_light_mps: {type: number, exclusiveMinimum: 0, default: 299792458.0}
      srp_1au_npm2: {type: number, minimum: 0, default: 4.56e-6}
      k2_moon: {type: number, default: 0.024}
      rho_exosphere_kgpm3: {type: number, minimum: 0, default: 1.0e-15}
  gravity:
    type: object
    additionalProperties: false
    default: {}
    properties:
      truth: {$ref: "#/$defs/gravity_model", default: {}}
      onboard: {$ref: "#/$defs/gravity_model", default: {}}
      mascons:
        description: "fit of the basin point mascons to the truth field (lunarmc.gravity.mascons.fit_basin_mascons): one point mass per basin of the mascon_mass_scale dims, fitted (GM, depth, position) to the field above base_degree on caps around the basins; used when forces.truth.mascons is on. Cached on disk by content (<results_dir>/.cache or $LUNARMC_CACHE_DIR)."
        type: object
        additionalProperties: false
        default: {}
        properties:
          base_degree: {description: "degree L of the long-wavelength part the basin signal is taken above (and that the dispersion leaves unchanged)", type: integer, minimum: 1, default: 8}
          fit_altitude_km: {description: height of the fit grid above the reference sphere, type: number, exclusiveMinimum: 0, default: 30.0}
          check_altitude_km: {description: height of the held-out check grid (shifted by half a step), type: number, exclusiveMinimum: 0, default: 60.0}
          cap_radius_deg: {description: radius of the cap sampled around each basin centre, type: number, exclusiveMinimum: 0, maximum: 90, default: 10.0}
          grid_step_deg: {description: spacing of the (nearly equal-area) sample grid, type: number, exclusiveMinimum: 0, maximum: 10, default: 1.0}
          depth_km:
            description: bounds of the fitted depths below the reference sphere (the lower bound is also the shallowest a dispersed point may go)
            type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 2
            maxItems: 2
            default: [10.0, 600.0]
          max_offset_deg: {description: largest shift of a fitted point from its basin centre, per latitude / longitude, type: number, exclusiveMinimum: 0, maximum: 30, default: 8.0}
  forces:
    type: object
    additionalProperties: false
    default: {}
    properties:
      truth: {$ref: "#/$defs/force_switches", default: {}}
      onboard: {$ref: "#/$defs/force_switches", default: {}}
  spacecraft:
    type: object
    additionalProperties: false
    default: {}
    properties:
      mass_kg: {type: number, exclusiveMinimum: 0, default: 2400.0}
      area_m2: {type: number, minimum: 0, default: 8.0}
      cr: {type: number, minimum: 0, default: 1.3}
      cd: {type: number, minimum: 0, default: 2.2}
  propagate:
    type: object
    additionalProperties: false
    default: {}
    properties:
      epoch_utc:
        type: string
        default: "2013-12-14T12:00:00Z"
      initial:
        type: object
        additionalProperties: false
        default: {}
        properties:
          type: {type: string, enum: [circular, state], default: circular}
          height_km: {type: number, exclusiveMinimum: 0, default: 200.0}
          inclination_deg: {type: number, minimum: 0, maximum: 180, default: 45.0}
          raan_deg: {type: number, default: 0.0}
          u_deg: {type: number, default: 0.0}
          frame:
            description: frame of the elements (mce) - the state type is always MCI
            type: string
            enum: [mce, mci]
            default: mce
          r_mci_m: {$ref: "#/$defs/vec3"}
          v_mci_mps: {$ref: "#/$defs/vec3"}
      duration_s: {type: number, exclusiveMinimum: 0, default: 180000.0}
      method: {type: string, enum: [rk4, dop853], default: rk4}
      dt_s: {type: number, exclusiveMinimum: 0, default: 10.0}
      rtol: {type: number, exclusiveMinimum: 0, default: 1.0e-11}
      atol: {type: number, exclusiveMinimum: 0, default: 1.0e-4}
      n_out: {type: integer, minimum: 2, default: 1801}
      model:
        description: which force model to propagate with
        type: string
        enum: [truth, onboard]
        default: truth
  toy:
    description: settings of the analytic toy missions (ishigami, linear) used to test the study machinery (lunarmc.mc.toy)
    type: object
    additionalProperties: false
    default: {}
    properties:
      ishigami:
        type: object
        additionalProperties: false
        properties:
          a: {type: number, description: "coefficient a of sin^2 x2 (default 7)"}
          b: {type: number, description: "coefficient b of x3^4 sin x1 (default 0.1)"}
          delay_s: {type: number, minimum: 0, description: wall-clock delay per run (tests interrupt a study with it)}
      linear:
        type: object
        additionalProperties: false
        properties:
          coefficients_y: {$ref: "#/$defs/linear_coefficients"}
          coefficients_z: {$ref: "#/$defs/linear_coefficients"}
          offset_m: {type: number, description: offset of y when the offset_model mismatch is on (default 0.75)}
          fail_above_m: {type: [number, "null"], description: a run with y above it fails (constraint_missed)}
  montecarlo:
    type: object
    additionalProperties: false
    default: {}
    properties:
      chunks:
        description: default number of chunk jobs per scenario (scatter/gather)
        type: integer
        minimum: 1
        default: 4
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.95}
      success_probability:
        description: success probability the run count is sized to demonstrate (zero-failure bound)
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.99
      descent: {$ref: "#/$defs/mission_sources", default: {}}
      rendezvous: {$ref: "#/$defs/mission_sources", default: {}}
      scenarios:
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [name, mission]
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_-]+$"}
            mission: {type: string, enum: [descent, rendezvous, ishigami, linear]}
            runs: {type: integer, minimum: 1, default: 100}
            sampler: {type: string, enum: [random, lhs, sobol, saltelli, oat], default: random}
            navigation: {type: string, enum: [perfect, filter], default: perfect}
            chunks: {type: [integer, "null"], minimum: 1, default: null}
            overrides:
              description: dotted.key=value overrides of the study config for this scenario
              type: array
              items: {type: string}
              default: []
            saltelli_n_base: {type: integer, minimum: 2, default: 64}
            oat_k_sigma: {type: number, exclusiveMinimum: 0, default: 3.0}
            series_runs:
              description: runs (by id) whose time series are stored; failed runs always are
              type: integer
              minimum: 0
              default: 20
  omission:
    description: force-model ranking by omission, open and closed loop (lunarmc.analysis.omission)
    type: object
    additionalProperties: false
    default: {}
    properties:
      missions:
        description: missions whose force ranking the workflow computes (null - the missions of study.missions)
        type: [array, "null"]
        items: {type: string, enum: [descent, rendezvous]}
        uniqueItems: true
        default: null
      refinement:
        description: the finer numerical reference (integrator_step, guidance_cycle) divides the steps by this
        type: integer
        minimum: 2
        default: 10
      rendezvous_step_s:
        description: largest RK4 step of the rendezvous replay's coasts, s
        type: number
        exclusiveMinimum: 0
        default: 5.0
      closed_loop:
        description: also the closed-loop rows (guidance, navigation and re-planning running)
        type: boolean
        default: true
  rendezvous:
    description: Mission B, four-impulse lunar-orbit rendezvous phasing (rendezvous.md)
    type: object
    additionalProperties: false
    default: {}
    properties:
      insertion:
        type: object
        additionalProperties: false
        default: {}
        properties:
          epoch_utc: {description: insertion epoch (lift-off + ~6 min), type: string, default: "2020-12-03T15:16:00Z"}
          perilune_height_km: {type: number, exclusiveMinimum: 0, default: 15.0}
          apolune_height_km: {type: number, exclusiveMinimum: 0, default: 180.0}
          arg_perilune_deg: {description: MCE, type: number, default: 108.7}
          true_anomaly_deg: {type: number, default: 0.0}
          inclination_deg: {description: "MCE; null = from the ascent site (with raan_deg)", type: [number, "null"], minimum: 0, maximum: 180, default: null}
          raan_deg: {description: "MCE; null = from the ascent site", type: [number, "null"], default: null}
          ascent_site:
            description: the orbit plane passes over this site (DE421 mean-Earth frame) at lift-off, downrange_deg before the insertion point
            type: object
            additionalProperties: false
            default: {}
            properties:
              lat_deg: {type: number, minimum: -90, maximum: 90, default: 43.1}
              lon_deg: {type: number, minimum: -360, maximum: 360, default: -51.9}
              downrange_deg: {type: number, minimum: 0, maximum: 90, default: 10.0}
              liftoff_utc: {type: string, default: "2020-12-03T15:10:00Z"}
      aim:
        description: the ascender's aim orbit (circular) and where/when it must be reached
        type: object
        additionalProperties: false
        default: {}
        properties:
          height_km: {type: number, exclusiveMinimum: 0, default: 210.0}
          u_deg: {type: number, minimum: 0, maximum: 360, default: 268.9}
          rev: {type: integer, minimum: 2, default: 25}
          time_after_insertion_h: {type: number, exclusiveMinimum: 0, maximum: 72, default: 51.0}
      orbiter:
        type: object
        additionalProperties: false
        default: {}
        properties:
          height_km: {type: number, exclusiveMinimum: 0, default: 200.0}
          ahead_km: {description: the aim point leads the orbiter by this along-track distance, type: number, minimum: 0, default: 50.0}
          delta_inclination_deg: {description: orbiter plane minus insertion plane at insertion, type: number, default: 0.0}
          delta_raan_deg: {type: number, default: 0.0}
      maneuvers:
        description: "revolution and MCE argument of latitude of maneuvers 1-4; u_deg null where the strategy makes it a design variable (2 for fixed_u; 2 and 4 for classical)"
        type: array
        minItems: 4
        maxItems: 4
        items:
          type: object
          additionalProperties: false
          required: [rev]
          properties:
            rev: {type: integer, minimum: 1}
            u_deg: {type: [number, "null"], minimum: 0, maximum: 360, default: null}
        default:
          - {rev: 4, u_deg: 270.0}
          - {rev: 9, u_deg: null}
          - {rev: 15, u_deg: 105.0}
          - {rev: 22, u_deg: 290.0}
      strategy: {type: string, enum: [fixed_u, classical], default: fixed_u}
      optimize: {description: "optimise u1, u3 (, u4) within the whole-maneuver windows; false keeps the configured u's", type: boolean, default: true}
      compare_classical: {description: also solve the classical strategy (u4 free) at the same u1, u3, type: boolean, default: true}
      model: {description: planning force model (forces/gravity blocks), type: string, enum: [truth, onboard, two_body], default: truth}
      gravity_degree: {description: "degree of the planning model's field; null = gravity.<model>.degree", type: [integer, "null"], minimum: 0, default: 20}
      vehicle:
        type: object
        additionalProperties: false
        default: {}
        properties:
          mass_kg: {type: number, exclusiveMinimum: 0, default: 750.0}
          area_m2: {type: number, minimum: 0, default: 4.0}
          cr: {type: number, minimum: 0, default: 1.3}
          ve_mps: {type: number, exclusiveMinimum: 0, default: 2900.0}
      finite:
        type: object
        additionalProperties: false
        default: {}
        properties:
          enabled: {type: boolean, default: true}
          slew_min: {type: number, minimum: 0, maximum: 15, default: 15.0}
          main_thrust_n: {description: 4 x 120 N, type: number, exclusiveMinimum: 0, default: 480.0}
          trim_thrust_n: {description: 2 x 10 N, type: number, exclusiveMinimum: 0, default: 20.0}
          trim_dv_mps: {type: number, minimum: 0, default: 0.3}
          step_s: {type: number, exclusiveMinimum: 0, default: 1.0}
          monte_carlo: {description: "the rendezvous Monte Carlo truth flies every maneuver as this finite burn (thrust arc centred on the impulse time, thrust inertially fixed along the executed delta-v, true mass); false = impulsive truth. Orbit determination and re-planning stay impulsive either way; independent of enabled (the plan's finite-burn report)", type: boolean, default: true}
      windows:
        type: object
        additionalProperties: false
        default: {}
        properties:
          enabled: {type: boolean, default: true}
          source: {type: string, enum: [config, geometry], default: config}
          ranges_deg:
            description: tracking-visible u ranges [AOS, LOS] per maneuver (MCE deg); keys are the strings "1".."4"
            type: object
            additionalProperties: false
            default: {}
            properties:
              "1": {$ref: "#/$defs/u_range", default: [59.0, 279.0]}
              "2": {$ref: "#/$defs/u_range", default: [52.0, 285.0]}
              "3": {$ref: "#/$defs/u_range", default: [57.0, 290.0]}
              "4": {$ref: "#/$defs/u_range", default: [64.0, 297.0]}
          maneuver_ranges_deg:
            description: whole-maneuver-visible u ranges (optimiser bounds), MCE deg
            type: object
            additionalProperties: false
            default: {}
            properties:
              "1": {$ref: "#/$defs/u_range", default: [104.0, 276.0]}
              "2": {$ref: "#/$defs/u_range", default: [97.0, 282.0]}
              "3": {$ref: "#/$defs/u_range", default: [100.0, 287.0]}
              "4": {$ref: "#/$defs/u_range", default: [106.0, 293.0]}
          aos_margin_min: {type: number, minimum: 0, default: 1.0}
          los_margin_min: {type: number, minimum: 0, default: 1.0}
          elevation_mask_deg: {type: number, minimum: -90, maximum: 90, default: 10.0}
          stations:
            type: array
            minItems: 1
            items:
              type: object
              additionalProperties: false
              required: [lat_deg, lon_deg]
              properties:
                name: {type: string}
                lat_deg: {type: number, minimum: -90, maximum: 90}
                lon_deg: {type: number, minimum: -360, maximum: 360}
                height_m: {type: number, default: 0.0}
            default:
              - {name: Kashi, lat_deg: 38.4214, lon_deg: 76.7144, height_m: 0.0}
              - {name: Jiamusi, lat_deg: 46.4939, lon_deg: 130.7706, height_m: 0.0}
              - {name: Neuquen, lat_deg: -38.1914, lon_deg: -70.1495, height_m: 0.0}
      correct:
        type: object
        additionalProperties: false
        default: {}
        properties:
          max_iter: {type: integer, minimum: 1, default: 25}
          tol_dv_mps: {type: number, exclusiveMinimum: 0, default: 1.0e-6}
          tol_u_rad: {type: number, exclusiveMinimum: 0, default: 1.0e-9}
          jacobian: {description: "exact fixed-u derivative, or the assembly as printed in the spec", type: string, enum: [exact, spec], default: exact}
      integrator:
        type: object
        additionalProperties: false
        default: {}
        properties:
          rtol: {type: number, exclusiveMinimum: 0, default: 1.0e-13}
          atol: {type: number, exclusiveMinimum: 0, default: 1.0e-7}
      optimizer:
        type: object
        additionalProperties: false
        default: {}
        properties:
          grid_deg: {type: number, exclusiveMinimum: 0, default: 8.0}
          polish_model: {type: boolean, default: false}
          maxfev_model: {type: integer, minimum: 1, default: 60}
      map:
        type: object
        additionalProperties: false
        default: {}
        properties:
          step_deg: {description: must divide 360, type: number, exclusiveMinimum: 0, default: 6.0}
          near_optimal_frac: {type: number, minimum: 0, default: 0.01}
          u1_slice_deg: {type: [number, "null"], default: null}
          refine_top: {description: best local minima of the grid re-converged in the planning model, type: integer, minimum: 0, default: 5}
  terrain:
    description: DEMs of the two hazard-avoidance phases (synthetic crater fields unless files are given)
    type: object
    additionalProperties: false
    default: {}
    properties:
      seed:
        description: seed of the synthetic DEM pair (null = study.seed)
        type: [integer, "null"]
        minimum: 0
        default: null
      coarse_dem:
        description: DEM seen from 2.4 km (any rasterio-readable file with a lunar CRS; {data_dir} allowed); null = synthetic
        type: [string, "null"]
        default: null
      fine_dem:
        description: DEM seen from 100 m; null = synthetic, centred on the best coarse site
        type: [string, "null"]
        default: null
      regional_dem:
        description: global/regional DEM (e.g. {data_dir}/LDEM_4.LBL) laid under the synthetic coarse field so the site's elevation and regional slope are real; null = none
        type: [string, "null"]
        default: null
      fine_per_coarse_site:
        description: number of top-ranked coarse candidates that get their own fine DEM and fine site selection (candidate 0 = fine_dem or the synthetic one; the others synthetic, generated in memory around each candidate with seed [terrain seed, k]); a run whose coarse site has none hovers over the coarse site without fine avoidance; null = all coarse candidates, at most 8 (each costs ~2 s of setup and ~16 MB)
        type: [integer, "null"]
        minimum: 1
        maximum: 8
        default: null
  descent:
    description: Mission A, six-phase closed-loop powered descent (Chang'e-3 style)
    type: object
    additionalProperties: false
    default: {}
    properties:
      inject_zero_thrust_run:
        description: reliability testing - Monte Carlo run id whose true thrust is zero (it must fail with its reason); null = none
        type: [integer, "null"]
        minimum: 0
        default: null
      epoch_utc:
        description: ignition time = periapsis passage of the preparation orbit (UTC, ISO 8601)
        type: string
        default: "2013-12-14T13:00:00Z"
      site:
        type: object
        additionalProperties: false
        default: {}
        properties:
          lat_deg: {description: ME planetocentric latitude, type: number, minimum: -90, maximum: 90, default: 44.12}
          lon_deg: {description: ME east longitude, type: number, minimum: -360, maximum: 360, default: -19.51}
          elevation_m: {description: site height above constants.r_moon_sphere_m, type: number, default: -2641.0}
      vehicle:
        type: object
        additionalProperties: false
        default: {}
        properties:
          mass_kg: {description: mass at the start of powered descent, type: number, exclusiveMinimum: 0, default: 2400.0}
          propellant_kg: {description: usable propellant at ignition (assumption), type: number, exclusiveMinimum: 0, default: 1300.0}
          thrust_min_n: {type: number, exclusiveMinimum: 0, default: 1500.0}
          thrust_max_n: {type: number, exclusiveMinimum: 0, default: 7500.0}
          exhaust_velocity_mps: {description: mass flow = thrust / exhaust velocity, type: number, exclusiveMinimum: 0, default: 2940.0}
          rate_limit_dps: {description: largest rate of change of the thrust direction (assumption), type: number, exclusiveMinimum: 0, default: 10.0}
      orbit:
        type: object
        additionalProperties: false
        default: {}
        properties:
          periapsis_height_m: {description: above constants.r_moon_sphere_m, type: number, default: 15000.0}
          apoapsis_height_m: {type: number, default: 100000.0}
          approach_azimuth_deg: {description: ground-track heading over the site, clockwise from north, type: number, default: 0.0}
          aim_iterations: {description: nominal runs that move the braking aim so the fast adjustment ends above the site, type: integer, minimum: 0, default: 2}
      phases:
        type: object
        additionalProperties: false
        default: {}
        properties:
          braking_end_height_m: {type: number, exclusiveMinimum: 0, default: 3000.0}
          braking_end_speed_mps: {type: number, exclusiveMinimum: 0, default: 57.0}
          braking_end_flight_path_deg: {description: surface velocity below the horizontal at the end of main braking, type: number, minimum: 0, maximum: 90, default: 70.0}
          adjust_end_height_m: {type: number, exclusiveMinimum: 0, default: 2400.0}
          coarse_hover_height_m: {type: number, exclusiveMinimum: 0, default: 100.0}
          fine_hover_height_m: {type: number, exclusiveMinimum: 0, default: 30.0}
          slow_end_height_m: {type: number, exclusiveMinimum: 0, default: 4.0}
      guidance:
        type: object
        additionalProperties: false
        default: {}
        properties:
          braking_cycle_s: {type: number, exclusiveMinimum: 0, default: 1.0}
          coast_cycle_s: {type: number, exclusiveMinimum: 0, default: 0.5}
          terminal_cycle_s: {type: number, exclusiveMinimum: 0, default: 0.1}
          braking_throttle: {description: design thrust of main braking / maximum (downrange margin), type: number, minimum: 0.5, maximum: 1.0, default: 0.95}
          braking_margin: {description: share of the maximum thrust the avoidance braking arcs plan with, type: number, minimum: 0.3, maximum: 1.0, default: 0.9}
          freeze_position_s: {type: number, exclusiveMinimum: 0, default: 20.0}
          freeze_s: {type: number, exclusiveMinimum: 0, default: 2.0}
          hold_s: {type: number, exclusiveMinimum: 0, default: 0.25}
          first_iterations: {type: integer, minimum: 1, default: 20}
          newton_tol: {type: number, exclusiveMinimum: 0, default: 1.0e-4}
          timeout_s: {type: number, exclusiveMinimum: 0, default: 3000.0}
          max_phase_s: {type: number, exclusiveMinimum: 0, default: 600.0}
          fine_max_diversion_m: {type: number, exclusiveMinimum: 0, default: 60.0}
          avoidance_max_tilt_deg: {type: number, minimum: 1, maximum: 80, default: 30.0}
      tolerances:
        description: terminal-condition tolerances (issue 3 where given, else assumptions)
        type: object
        additionalProperties: false
        default: {}
        properties:
          braking_height_m: {type: number, exclusiveMinimum: 0, default: 10.0}
          braking_speed_mps: {type: number, exclusiveMinimum: 0, default: 0.5}
          adjust_horizontal_speed_mps: {type: number, exclusiveMinimum: 0, default: 0.1}
          adjust_tilt_deg: {type: number, exclusiveMinimum: 0, default: 1.0}
          coarse_speed_mps: {type: number, exclusiveMinimum: 0, default: 0.1}
          coarse_height_m: {type: number, exclusiveMinimum: 0, default: 1.0}
          fine_speed_mps: {type: number, exclusiveMinimum: 0, default: 0.1}
          fine_height_m: {type: number, exclusiveMinimum: 0, default: 0.5}
          slow_speed_mps: {type: number, exclusiveMinimum: 0, default: 0.05}
          slow_height_m: {type: number, exclusiveMinimum: 0, default: 0.2}
          hover_position_m: {type: number, exclusiveMinimum: 0, default: 1.0}
          touchdown_vertical_mps: {type: number, exclusiveMinimum: 0, default: 4.0}
          touchdown_horizontal_mps: {type: number, exclusiveMinimum: 0, default: 1.0}
      navigation:
        description: stand-in estimate errors of `descent nominal --navigation noisy` (until the filter)
        type: object
        additionalProperties: false
        default: {}
        properties:
          filter:
            description: settings of the onboard EKF (lunarmc.navigation.descent.FilterConfig, validated there)
            type: object
            default: {}
          position_sigma_m: {type: number, minimum: 0, default: 0.0}
          velocity_sigma_mps: {type: number, minimum: 0, default: 0.0}
          correlation_time_s: {type: number, exclusiveMinimum: 0, default: 20.0}
      optimal:
        description: open-loop fuel-optimal reference (direct multiple shooting, SLSQP)
        type: object
        additionalProperties: false
        default: {}
        properties:
          enabled: {type: boolean, default: true}
          segments_braking: {type: integer, minimum: 4, default: 24}
          segments_adjust: {type: integer, minimum: 2, default: 5}
          segments_arc: {type: integer, minimum: 2, default: 5}
          substeps: {description: RK4 sub-steps per segment, type: integer, minimum: 1, default: 8}
          max_iterations: {type: integer, minimum: 1, default: 300}
      truth_gravity_table:
        description: >-
          Monte Carlo descents - the truth SH field tabulated along the descent corridor
          (lunarmc.descent.gravity_table; tricubic interpolation of the non-central part, the
          exact sum outside the box; central term and mascons exact). Default grid vs the
          exact LP165P degree-50 sum: max 1e-10 m/s^2 over the box (tests/test_gravity_table.py)
        type: object
        additionalProperties: false
        default: {}
        properties:
          enabled: {type: boolean, default: true}
          along_spacing_m: {type: number, exclusiveMinimum: 0, default: 2000.0}
          cross_spacing_m: {type: number, exclusiveMinimum: 0, default: 2000.0}
          radial_spacing_m: {type: number, exclusiveMinimum: 0, default: 1000.0}
          along_margin_m: {type: number, minimum: 0, default: 30000.0}
          cross_margin_m: {type: number, minimum: 0, default: 8000.0}
          below_margin_m: {type: number, minimum: 0, default: 4000.0}
          above_margin_m: {type: number, minimum: 0, default: 6000.0}
      output:
        type: object
        additionalProperties: false
        default: {}
        properties:
          record_every: {description: trajectory row every n-th step, type: integer, minimum: 1, default: 1}
          figures: {type: boolean, default: true}
          max_rows: {type: integer, minimum: 16, default: 20000}
