$schema: "https://json-schema.org/draft/2020-12/schema"
title: vicdmp configuration
description: Every tunable of the vicdmp workflow (config.yaml). Units are in config.yaml's comments.
type: object
definitions:
  positive: {type: number, exclusiveMinimum: 0}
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
      kind: {enum: [force, body]}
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
      offset: {$ref: "#/definitions/vec3"}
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
      format: {enum: [parquet, csv, libfranka]}
      pattern: {type: [string, "null"], default: null}
      sample_rate: {$ref: "#/definitions/positive"}
      min_samples: {type: integer, minimum: 2}
      quat_norm_tol: {$ref: "#/definitions/positive"}
      rot_orth_tol: {$ref: "#/definitions/positive"}
    required: [dir, format, sample_rate, min_samples, quat_norm_tol, rot_orth_tol]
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
        additionalProperties:
          type: object
          properties:
            t0: {type: number, minimum: 0}
            t1: {type: number, minimum: 0}
          additionalProperties: false
      median_window: {type: number, minimum: 0}
      max_gap: {type: number, minimum: 0}
      outlier_factor: {$ref: "#/definitions/positive"}
      outlier_min_jump: {type: number, minimum: 0}
      outlier_min_angle: {type: number, minimum: 0}
      position_interp: {enum: [linear, cubic]}
      min_speed: {type: number, minimum: 0}
      min_angular_speed: {type: number, minimum: 0}
      max_demo_ratio: {type: number, exclusiveMinimum: 1}
    required: [T, hold, rate, onset_threshold, smoothing, overrides]
  logmap:
    type: object
    properties:
      chart: {enum: [mean, first, identity]}
    required: [chart]
  gmr:
    type: object
    properties:
      n_components: {type: integer, minimum: 1}
      mode: {enum: [joint, per_dim]}
      reg_covar: {type: number, minimum: 0}
      n_init: {type: integer, minimum: 1}
      max_iter: {type: integer, minimum: 1}
      rate: {$ref: "#/definitions/positive"}
    required: [n_components, mode, reg_covar, n_init, max_iter, rate]
  stiffness:
    type: object
    properties:
      variant: {enum: [std, authors]}
      translation: {$ref: "#/definitions/bounds"}
      rotation: {$ref: "#/definitions/bounds"}
    required: [variant, translation, rotation]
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
  robot:
    type: object
    properties:
      ee_frame: {type: string}
      armature: {$ref: "#/definitions/vec7"}
      damping: {$ref: "#/definitions/vec7"}
      timestep: {type: number, exclusiveMinimum: 0, maximum: 0.01}
      q_home: {$ref: "#/definitions/vec7"}
      finger_opening: {type: number, minimum: 0, maximum: 0.04}
      integrator: {enum: [implicitfast, euler, implicit, rk4]}
      self_collision: {enum: [srdf, "off", all]}
      friction:
        type: object
        properties:
          phi1: {$ref: "#/definitions/vec7"}
          phi2: {$ref: "#/definitions/vec7"}
          phi3: {$ref: "#/definitions/vec7"}
          frictionloss:
            oneOf:
              - {type: number, minimum: 0}
              - {type: array, items: {type: number, minimum: 0}, minItems: 7, maxItems: 7}
          solimp: {type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 3, maxItems: 3}
        required: [phi1, phi2, phi3]
        additionalProperties: false
    required: [ee_frame, armature, damping, timestep, q_home]
  controller:
    type: object
    properties:
      profile: {type: string}
      profiles:
        type: object
        additionalProperties:
          type: object
          properties:
            damping: {enum: [inertia, sqrt2k, 2sqrtk]}
            orientation_error: {enum: [rotvec, quatvec]}
            damped_velocity: {enum: [error, absolute]}
            torque_rate_limit: {type: [number, "null"], minimum: 0}
            nullspace_projector: {enum: [dynamic, kinematic]}
          additionalProperties: false
      damping: {enum: [inertia, sqrt2k, 2sqrtk]}
      zeta: {$ref: "#/definitions/positive"}
      orientation_error: {enum: [rotvec, quatvec]}
      damped_velocity: {enum: [error, absolute]}
      torque_rate_limit: {type: [number, "null"], minimum: 0}
      nullspace_projector: {enum: [dynamic, kinematic]}
      nullspace:
        type: object
        properties:
          stiffness: {type: number, minimum: 0}
          damping: {type: number, minimum: 0}
          posture: {$ref: "#/definitions/vec7"}
          limit_margin: {type: number, minimum: 0}
          limit_stiffness: {type: number, minimum: 0}
        required: [stiffness, damping]
      divergence:
        type: object
        properties:
          max_position_error: {$ref: "#/definitions/positive"}
          max_orientation_error: {$ref: "#/definitions/positive"}
        required: [max_position_error, max_orientation_error]
      dynamics_update_every: {type: integer, minimum: 1}
      tank: {$ref: "#/definitions/tank"}
    required: [zeta, nullspace, divergence]
  scene:
    type: object
    properties:
      table:
        type: object
        properties:
          height: {type: number}
          size: {$ref: "#/definitions/vec3"}
          position: {type: array, items: {type: number}, minItems: 2, maxItems: 2}
        required: [height, size, position]
      cup:
        type: object
        properties:
          radius: {$ref: "#/definitions/positive"}
          height: {$ref: "#/definitions/positive"}
          wall: {$ref: "#/definitions/positive"}
          mass: {$ref: "#/definitions/positive"}
          n_walls: {type: integer, minimum: 6}
          free: {type: boolean}
        required: [radius, height, wall, mass]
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
        properties:
          exit_speed: {type: [number, "null"], minimum: 0}
          gravity: {$ref: "#/definitions/positive"}
    required: [table, cup, cups, bottles]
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
    properties:
      rate_hz: {$ref: "#/definitions/positive"}
      stiffness_scale: {$ref: "#/definitions/positive"}
  generate:
    type: object
    properties:
      n_demos: {type: integer, minimum: 2}
      sample_rate: {$ref: "#/definitions/positive"}
      bottle: {type: string}
      cup: {type: string}
      onset_blend: {type: number, minimum: 0}    # s
      feasibility:
        type: object
        properties:
          posture_gain: {type: number, minimum: 0}
          q_seed: {type: [array, "null"], items: {type: number}, minItems: 7, maxItems: 7}   # rad
  experiments:
    type: object
    properties:
      trials: {type: integer, minimum: 1}
      selected: {type: [array, "null"], items: {type: string}}
      hold: {type: number, minimum: 0}
      max_sim_time: {type: [number, "null"], exclusiveMinimum: 0}
      log_dtype: {enum: [float32, float64]}
      record_all_trials: {type: boolean}
      reference_cup: {type: string}
      q_seed: {type: [array, "null"], items: {type: number}, minItems: 7, maxItems: 7}   # rad
      reference_bottle: {type: string}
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
      variation:
        type: object
        properties:
          cup_shift: {type: number, minimum: 0}
          q_init_std: {type: number, minimum: 0}
          mass_rel: {type: number, minimum: 0, maximum: 0.9}
          com_shift: {type: number, minimum: 0}
          fill_rel: {type: number, minimum: 0, maximum: 0.9}
          position_noise: {type: number, minimum: 0}
          orientation_noise: {type: number, minimum: 0}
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
      scenarios:
        type: object
        additionalProperties:
          type: object
          properties:
            experiment: {type: string}
            sweep: {enum: [translation, rotation]}
            cup: {type: string}
            bottle: {type: string}
            goal: {enum: [cup, learned]}
            goal_scaling: {enum: [goal, none, spatial]}      # goal: the paper's per-axis G = g - y0 | none | spatial: one rotation + uniform scale
            stiffness_scaling: {enum: [goal, none, range]}   # default: none with goal_scaling none, else goal; range: affine map onto the new range
            controller:
              type: object
              properties:
                profile: {type: string}
                damping: {enum: [inertia, sqrt2k, 2sqrtk]}
                zeta: {$ref: "#/definitions/positive"}
                orientation_error: {enum: [rotvec, quatvec]}
                damped_velocity: {enum: [error, absolute]}
                torque_rate_limit: {type: [number, "null"], minimum: 0}
                nullspace_projector: {enum: [dynamic, kinematic]}
                tank: {$ref: "#/definitions/tank"}
              additionalProperties: false
            base: {type: string, description: "unperturbed scenario whose settings and trials this one repeats"}
            perturbation: {$ref: "#/definitions/perturbation"}
            stiffness:
              type: object
              properties:
                mode: {enum: [learned, constant, generalized, payload]}
                translation: {type: [number, string]}
                rotation: {type: [number, string]}
                start: {type: array, items: {type: number}, minItems: 6, maxItems: 6}
                goal: {type: array, items: {type: number}, minItems: 6, maxItems: 6}
              required: [mode]
              additionalProperties: false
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
  paths:
    type: object
    properties:
      interim: {type: string}
      reports: {type: string}
      logs: {type: string}
    required: [interim, reports, logs]
required: [seed, demos, align, logmap, gmr, stiffness, dmp, robot, controller, scene, experiments, paths]
