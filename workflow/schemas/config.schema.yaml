$schema: "https://json-schema.org/draft/2020-12/schema"
title: vicdmp configuration
type: object
description: >-
  Every tunable of the vicdmp workflow (config.yaml). Units are in config.yaml's comments. Read by
  vicdmp.config (load, validate, fill the `default`s below, cross-field checks); every object is closed
  (additionalProperties false) and each enum is defined once under definitions.
definitions:
  positive: {type: number, exclusiveMinimum: 0}
  range: {type: array, items: {type: number}, minItems: 2, maxItems: 2, description: "[low, high]"}
  std3:
    description: a standard deviation >= 0, one for all axes or one per axis
    oneOf:
      - {type: number, minimum: 0}
      - {type: array, items: {type: number, minimum: 0}, minItems: 3, maxItems: 3}
  # ---- enums (vicdmp.config.enum reads them; the modules' constants come from here)
  demo_format: {enum: [parquet, csv, libfranka]}
  position_interp: {enum: [linear, cubic]}
  chart: {enum: [mean, first, identity]}
  gmr_mode: {enum: [joint, per_dim]}
  stiffness_variant: {enum: [std, authors]}
  integrator: {enum: [implicitfast, euler, implicit, rk4]}
  self_collision: {enum: [srdf, "off", all]}
  damping: {enum: [sqrt2k, 2sqrtk, inertia]}
  orientation_error: {enum: [rotvec, quatvec]}
  damped_velocity: {enum: [error, absolute]}
  nullspace_projector: {enum: [dynamic, kinematic]}
  torque_rate_limit: {type: [number, "null"], minimum: 0}
  log_dtype: {enum: [float32, float64]}
  sweep: {enum: [translation, rotation]}
  goal: {enum: [cup, learned]}
  goal_scaling: {enum: [goal, none, spatial]}       # goal: the paper's per-axis G = g - y0 | none | spatial: one rotation + uniform scale
  stiffness_scaling: {enum: [goal, none, range]}    # default: none with goal_scaling none, else goal; range: affine map onto the new range
  stiffness_mode: {enum: [learned, constant, generalized, payload]}
  perturbation_kind: {enum: [force, body]}
  q_seed: {type: [array, "null"], items: {type: number}, minItems: 7, maxItems: 7}   # rad
  controller_settings:
    type: object
    description: the conventions a controller profile sets (and a scenario or the controller section may override)
    properties:
      damping: {$ref: "#/definitions/damping"}
      orientation_error: {$ref: "#/definitions/orientation_error"}
      damped_velocity: {$ref: "#/definitions/damped_velocity"}
      torque_rate_limit: {$ref: "#/definitions/torque_rate_limit"}
      nullspace_projector: {$ref: "#/definitions/nullspace_projector"}
    additionalProperties: false
  vec3: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
  vec7: {type: array, items: {type: number}, minItems: 7, maxItems: 7}
  tank:
    type: object
    description: energy tank of the controller (Ferraguti et al. 2013), J
    properties:
      enabled: {type: boolean}
      initial: {type: number, minimum: 0}
      max: {type: number, minimum: 0}
      min: {type: number, minimum: 0}
    additionalProperties: false
  perturbation:
    type: object
    description: push test (vicdmp.sim.perturbation); force pulse or moving capsule
    properties:
      kind: {$ref: "#/definitions/perturbation_kind"}
      name: {type: string}
      at: {type: string}
      magnitude: {type: number, minimum: 0}
      direction: {$ref: "#/definitions/vec3"}
      start: {type: number, minimum: 0}
      duration: {$ref: "#/definitions/positive"}
      radius: {$ref: "#/definitions/positive"}
      length: {$ref: "#/definitions/positive"}
      axis: {$ref: "#/definitions/vec3"}
      speed: {$ref: "#/definitions/positive"}
      time: {type: number, minimum: 0}
      travel: {$ref: "#/definitions/positive"}
      offset: {$ref: "#/definitions/vec3", default: [0.0, 0.0, 0.0]}   # m, kind body: the sweep passes the reference TCP + offset
    required: [kind, name, direction]
    allOf:
      - if: {properties: {kind: {const: force}}}
        then: {required: [at, magnitude, start, duration]}
      - if: {properties: {kind: {const: body}}}
        then: {required: [radius, length, axis, speed, time, travel]}
    additionalProperties: false
  bounds:
    type: object
    properties:
      kmin: {$ref: "#/definitions/positive"}
      kmax: {$ref: "#/definitions/positive"}
    required: [kmin, kmax]
    additionalProperties: false
properties:
  seed: {type: integer, minimum: 0}
  demos:
    type: object
    properties:
      dir: {type: string}
      format: {$ref: "#/definitions/demo_format"}
      pattern: {type: [string, "null"], default: null}
      sample_rate: {$ref: "#/definitions/positive"}
      min_samples: {type: integer, minimum: 2}
      quat_norm_tol: {$ref: "#/definitions/positive"}
      rot_orth_tol: {$ref: "#/definitions/positive"}
    required: [dir, format, sample_rate, min_samples, quat_norm_tol, rot_orth_tol]
    additionalProperties: false
  align:
    type: object
    properties:
      T: {$ref: "#/definitions/positive"}
      hold: {type: number, minimum: 0}
      rate: {$ref: "#/definitions/positive"}
      onset_threshold: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      smoothing: {$ref: "#/definitions/positive"}
      overrides:
        type: object
        default: {}
        additionalProperties:
          type: object
          properties:
            t0: {type: number, minimum: 0}
            t1: {type: number, minimum: 0}
          additionalProperties: false
      median_window: {type: number, minimum: 0, default: 0.05}
      max_gap: {type: number, minimum: 0, default: 0.5}
      outlier_factor: {type: number, exclusiveMinimum: 0, default: 50.0}
      outlier_min_jump: {type: number, minimum: 0, default: 0.005}
      outlier_min_angle: {type: number, minimum: 0, default: 0.02}
      position_interp: {$ref: "#/definitions/position_interp", default: linear}
      min_speed: {type: number, minimum: 0, default: 0.005}
      min_angular_speed: {type: number, minimum: 0, default: 0.02}
      max_demo_ratio: {type: number, exclusiveMinimum: 1, default: 3.0}
    required: [T, hold, rate, onset_threshold, smoothing]
    additionalProperties: false
  logmap:
    type: object
    properties:
      chart: {$ref: "#/definitions/chart"}
    required: [chart]
    additionalProperties: false
  gmr:
    type: object
    properties:
      n_components: {type: integer, minimum: 1}
      mode: {$ref: "#/definitions/gmr_mode"}
      reg_covar: {type: number, minimum: 0}
      n_init: {type: integer, minimum: 1}
      max_iter: {type: integer, minimum: 1}
      rate: {$ref: "#/definitions/positive"}
    required: [n_components, mode, reg_covar, n_init, max_iter, rate]
    additionalProperties: false
  stiffness:
    type: object
    properties:
      variant: {$ref: "#/definitions/stiffness_variant"}
      translation: {$ref: "#/definitions/bounds"}
      rotation: {$ref: "#/definitions/bounds"}
    required: [variant, translation, rotation]
    additionalProperties: false
  dmp:
    type: object
    properties:
      n_basis: {type: integer, minimum: 2}
      alpha_x: {$ref: "#/definitions/positive"}
      alpha: {$ref: "#/definitions/positive"}
      width_factor: {$ref: "#/definitions/positive"}
      regularization: {type: number, minimum: 0}
      amplitude_eps: {type: number, minimum: 0}
    required: [n_basis, alpha_x, alpha]
    additionalProperties: false
  robot:
    type: object
    properties:
      ee_frame: {type: string}
      armature: {$ref: "#/definitions/vec7"}
      damping: {$ref: "#/definitions/vec7"}
      timestep: {type: number, exclusiveMinimum: 0, maximum: 0.01}
      q_home: {$ref: "#/definitions/vec7"}
      finger_opening: {type: number, minimum: 0, maximum: 0.04, default: 0.0}
      integrator: {$ref: "#/definitions/integrator", default: implicitfast}
      self_collision: {$ref: "#/definitions/self_collision", default: srdf}
      friction:
        type: object
        properties:
          phi1: {$ref: "#/definitions/vec7"}
          phi2: {$ref: "#/definitions/vec7"}
          phi3: {$ref: "#/definitions/vec7"}
          frictionloss:
            default: 0.0
            oneOf:
              - {type: number, minimum: 0}
              - {type: array, items: {type: number, minimum: 0}, minItems: 7, maxItems: 7}
          solimp: {type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 3, maxItems: 3}
        required: [phi1, phi2, phi3]
        additionalProperties: false
    required: [ee_frame, armature, damping, timestep, q_home]
    additionalProperties: false
  controller:
    type: object
    properties:
      profile: {type: string}
      profiles:
        type: object
        additionalProperties: {$ref: "#/definitions/controller_settings"}
      damping: {$ref: "#/definitions/damping"}
      zeta: {$ref: "#/definitions/positive"}
      orientation_error: {$ref: "#/definitions/orientation_error"}
      damped_velocity: {$ref: "#/definitions/damped_velocity"}
      torque_rate_limit: {$ref: "#/definitions/torque_rate_limit"}
      nullspace_projector: {$ref: "#/definitions/nullspace_projector"}
      nullspace:
        type: object
        properties:
          stiffness: {type: number, minimum: 0}
          damping: {type: number, minimum: 0}
          posture: {$ref: "#/definitions/vec7"}
          limit_margin: {type: number, minimum: 0, default: 0.0}
          limit_stiffness: {type: number, minimum: 0, default: 0.0}
        required: [stiffness, damping]
        additionalProperties: false
      divergence:
        type: object
        properties:
          max_position_error: {$ref: "#/definitions/positive"}
          max_orientation_error: {$ref: "#/definitions/positive"}
        required: [max_position_error, max_orientation_error]
        additionalProperties: false
      dynamics_update_every: {type: integer, minimum: 1, default: 1}
      tank: {$ref: "#/definitions/tank", default: {enabled: false}}
    required: [zeta, nullspace, divergence]
    additionalProperties: false
  scene:
    type: object
    properties:
      gravity: {type: number, exclusiveMinimum: 0, default: 9.81}   # m/s², the scene's, the liquid's and the payload's
      table:
        type: object
        properties:
          height: {type: number}
          size: {$ref: "#/definitions/vec3"}
          position: {type: array, items: {type: number}, minItems: 2, maxItems: 2}
        required: [height, size, position]
        additionalProperties: false
      cup:
        type: object
        properties:
          radius: {$ref: "#/definitions/positive"}
          height: {$ref: "#/definitions/positive"}
          wall: {$ref: "#/definitions/positive"}
          mass: {$ref: "#/definitions/positive"}
          n_walls: {type: integer, minimum: 6, default: 16}
          free: {type: boolean, default: false}
          sleep_tolerance: {type: [number, "null"], exclusiveMinimum: 0, default: 1.0e-3}
        required: [radius, height, wall, mass]
        additionalProperties: false
      cups:
        type: object
        minProperties: 1
        additionalProperties: {$ref: "#/definitions/vec3"}
      bottles:
        type: object
        minProperties: 1
        additionalProperties:
          type: object
          properties:
            mass: {$ref: "#/definitions/positive"}
            length: {$ref: "#/definitions/positive"}
            radius: {$ref: "#/definitions/positive"}
            com: {$ref: "#/definitions/vec3"}
            mouth: {$ref: "#/definitions/vec3"}
            pour_angle_deg: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 180}
            fill_ml: {$ref: "#/definitions/positive"}
            capacity_ml: {$ref: "#/definitions/positive"}   # ml, volume the bottle holds (sets pour_angle_deg)
            mouth_radius: {$ref: "#/definitions/positive"}
          required: [mass, length, radius, com, mouth, pour_angle_deg, fill_ml, mouth_radius]
          additionalProperties: false
      liquid:
        type: object
        default: {}
        properties:
          exit_speed: {type: [number, "null"], minimum: 0, default: null}
        additionalProperties: false
    required: [table, cup, cups, bottles]
    additionalProperties: false
  sim_vs_real:
    type: object
    properties:
      dir: {type: string}
      reference: {type: string}
      executed: {type: string}
      stiffness:
        type: array
        items: {type: number, minimum: 0}
        minItems: 6
        maxItems: 6
      bottle: {type: string}
      windows:
        type: array
        minItems: 1
        items: {type: array, items: {type: number, minimum: 0}, minItems: 2, maxItems: 2}
    required: [dir, reference, executed, stiffness, bottle, windows]
    additionalProperties: false
  recording:
    type: object
    default: {}
    properties:
      rate_hz: {type: number, exclusiveMinimum: 0, default: 50.0}
      stiffness_scale: {type: number, exclusiveMinimum: 0, default: 2.0e-4}
    additionalProperties: false
  generate:
    type: object
    default: {}
    description: synthetic demonstrations (vicdmp generate-demos); defaults matched to ../shared/demos/franka-pouring
    properties:
      n_demos: {type: integer, minimum: 2, default: 8}
      sample_rate: {type: number, exclusiveMinimum: 0, default: 500.0}
      duration: {$ref: "#/definitions/range", default: [6.0, 9.6]}
      idle_start: {$ref: "#/definitions/range", default: [0.05, 0.6]}
      idle_end: {$ref: "#/definitions/range", default: [0.05, 1.8]}
      start_position: {$ref: "#/definitions/vec3", default: [0.43, 0.0, 0.78]}
      start_quat: {type: array, items: {type: number}, minItems: 4, maxItems: 4, default: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]}
      start_std: {$ref: "#/definitions/std3", default: [0.045, 0.015, 0.02]}
      via_std: {$ref: "#/definitions/std3", default: [0.05, 0.06, 0.035]}
      goal_std: {$ref: "#/definitions/std3", default: 0.006}
      onset_blend: {type: number, minimum: 0, default: 0.3}    # s
      reach_fraction: {$ref: "#/definitions/range", default: [0.5, 0.55]}
      settle_fraction: {$ref: "#/definitions/range", default: [0.62, 0.68]}
      pour_start: {$ref: "#/definitions/range", default: [0.62, 0.64]}
      peak_shift: {$ref: "#/definitions/range", default: [0.1, 0.35]}
      pour_peak_shift: {type: number, default: 0.2}
      yaw_deg: {type: number, default: 6.2}
      pitch_deg: {type: number, default: 18.3}
      pitch_fraction: {type: number, default: 0.6}
      tilt_reach_deg: {type: number, default: 20.0}
      tilt_settle_deg: {type: number, default: 55.0}
      pour_angle_deg: {type: number, default: 97.0}
      orientation_std_deg:
        type: object
        default: {}
        properties:
          start: {type: number, minimum: 0, default: 1.0}
          mid: {type: number, minimum: 0, default: 5.0}
          goal: {type: number, minimum: 0, default: 0.7}
        additionalProperties: false
      orientation_window: {$ref: "#/definitions/range", default: [0.05, 0.62]}
      bottle: {type: string, default: plastic}
      cup: {type: string, default: middle}
      mouth_clearance: {type: number, default: 0.07}
      noise_position: {type: number, minimum: 0, default: 1.0e-4}
      noise_orientation_deg: {type: number, minimum: 0, default: 0.05}
      drift_position: {type: number, minimum: 0, default: 1.0e-4}
      drift_orientation_deg: {type: number, minimum: 0, default: 0.02}
      feasibility:
        type: object
        default: {}
        properties:
          check: {type: boolean, default: true}
          rate: {type: number, exclusiveMinimum: 0, default: 20.0}
          max_speed_fraction: {type: number, exclusiveMinimum: 0, default: 1.0}
          min_limit_margin: {type: number, minimum: 0, default: 0.05}
          posture_gain: {type: number, minimum: 0, default: 0.5}
          q_seed: {$ref: "#/definitions/q_seed", default: null}
        additionalProperties: false
    additionalProperties: false
  experiments:
    type: object
    properties:
      trials: {type: integer, minimum: 1}
      selected: {type: [array, "null"], items: {type: string}, default: null}
      hold: {type: number, minimum: 0}
      max_sim_time: {type: [number, "null"], exclusiveMinimum: 0, default: null}
      log_dtype: {$ref: "#/definitions/log_dtype", default: float32}
      record_all_trials: {type: boolean, default: false}
      reference_cup: {type: string, default: middle}
      q_seed: {$ref: "#/definitions/q_seed", default: null}
      reference_bottle: {type: string, default: plastic}
      goal_clearance: {type: number, minimum: 0, default: 0.01}
      phases:
        type: object
        additionalProperties:
          type: array
          items: {type: [number, "null"]}
          minItems: 2
          maxItems: 2
      k_limits:
        type: object
        properties:
          translation: {type: array, items: {type: number, minimum: 0}, minItems: 2, maxItems: 2}
          rotation: {type: array, items: {type: number, minimum: 0}, minItems: 2, maxItems: 2}
        required: [translation, rotation]
        additionalProperties: false
      variation:
        type: object
        default: {}
        properties:
          cup_shift: {type: number, minimum: 0, default: 0.0}
          q_init_std: {type: number, minimum: 0, default: 0.0}
          mass_rel: {type: number, minimum: 0, maximum: 0.9, default: 0.0}
          com_shift: {type: number, minimum: 0, default: 0.0}
          fill_rel: {type: number, minimum: 0, maximum: 0.9, default: 0.0}
          position_noise: {type: number, minimum: 0, default: 0.0}
          orientation_noise: {type: number, minimum: 0, default: 0.0}
        additionalProperties: false
      success:
        type: object
        properties:
          spill_tolerance: {type: number, minimum: 0, exclusiveMaximum: 1}
          contact_force_max: {type: number, minimum: 0}
          sensitivity:
            type: object
            properties:
              spill_tolerance: {type: array, minItems: 1, items: {type: number, minimum: 0, exclusiveMaximum: 1}}
              contact_force_max: {type: array, minItems: 1, items: {type: number, minimum: 0}}
            required: [spill_tolerance, contact_force_max]
            additionalProperties: false
        required: [spill_tolerance, contact_force_max, sensitivity]
        additionalProperties: false
      payload:
        type: object
        properties:
          sag_fraction: {$ref: "#/definitions/positive"}
        required: [sag_fraction]
        additionalProperties: false
      scenarios:
        type: object
        # x-fill false: no default is written into a scenario (a perturbed one takes its base's keys);
        # vicdmp.config.scenario resolves one: its base's keys, then these defaults, then stiffness_scaling
        # (none with goal_scaling none, else goal)
        x-fill: false
        additionalProperties:
          type: object
          properties:
            experiment: {type: string, default: ""}
            sweep: {$ref: "#/definitions/sweep"}
            cup: {type: string}
            bottle: {type: string}
            goal: {$ref: "#/definitions/goal", default: cup}
            goal_scaling: {$ref: "#/definitions/goal_scaling", default: goal}
            stiffness_scaling: {$ref: "#/definitions/stiffness_scaling"}
            controller:
              type: object
              properties:
                profile: {type: string}
                damping: {$ref: "#/definitions/damping"}
                zeta: {$ref: "#/definitions/positive"}
                orientation_error: {$ref: "#/definitions/orientation_error"}
                damped_velocity: {$ref: "#/definitions/damped_velocity"}
                torque_rate_limit: {$ref: "#/definitions/torque_rate_limit"}
                nullspace_projector: {$ref: "#/definitions/nullspace_projector"}
                tank: {$ref: "#/definitions/tank"}
              default: {}
              additionalProperties: false
            base: {type: string, description: "unperturbed scenario whose settings and trials this one repeats"}
            perturbation: {$ref: "#/definitions/perturbation"}
            stiffness:
              type: object
              properties:
                mode: {$ref: "#/definitions/stiffness_mode"}
                translation: {anyOf: [{type: number}, {const: learned}], default: learned}   # N/m, or the learned profile
                rotation: {anyOf: [{type: number}, {const: learned}], default: learned}      # N·m/rad, or the learned profile
                start: {type: array, items: {type: number}, minItems: 6, maxItems: 6}
                goal: {type: array, items: {type: number}, minItems: 6, maxItems: 6}
              required: [mode]
              allOf:   # what each mode needs; the values' k_limits are checked by vicdmp.config
                - if: {properties: {mode: {const: constant}}}
                  then: {required: [translation, rotation], properties: {translation: {type: number}, rotation: {type: number}}}
                - if: {properties: {mode: {const: generalized}}}
                  then: {required: [start, goal]}
              additionalProperties: false
          description: "a scenario with cup, bottle and stiffness, or one with a base (the scenario it perturbs)"
          anyOf:
            - required: [cup, bottle, stiffness]
            - required: [base]
          additionalProperties: false
      push:
        type: object
        properties:
          tolerance: {$ref: "#/definitions/positive"}
          confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
        required: [tolerance, confidence]
        additionalProperties: false
    required: [trials, hold, k_limits, payload, phases, push, scenarios, success]
    additionalProperties: false
  paths:
    type: object
    properties:
      interim: {type: string}
      reports: {type: string}
      logs: {type: string}
    required: [interim, reports, logs]
    additionalProperties: false
required: [seed, demos, align, logmap, gmr, stiffness, dmp, robot, controller, scene, experiments, paths]
additionalProperties: false
