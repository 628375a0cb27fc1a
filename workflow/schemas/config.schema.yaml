$schema: "https://json-schema.org/draft/2020-12/schema"
title: vicdmp configuration
description: Every tunable of the vicdmp workflow (config.yaml). Units are in config.yaml's comments.
type: object
definitions:
  positive: {type: number, exclusiveMinimum: 0}
  vec3: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
  vec7: {type: array, items: {type: number}, minItems: 7, maxItems: 7}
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
  paths:
    type: object
    properties:
      interim: {type: string}
      reports: {type: string}
      logs: {type: string}
    required: [interim, reports, logs]
required: [seed, demos, align, logmap, gmr, stiffness, dmp, paths]
