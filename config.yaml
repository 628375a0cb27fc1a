# vicdmp configuration: every tunable of the workflow, with its unit.
# Validated against workflow/schemas/config.schema.yaml when Snakemake starts.
# Paths are relative to the working directory of `snakemake` (the repo root).

seed: 20260413                 # root seed; every random draw derives from it

# ---------------------------------------------------------------- demonstrations
demos:
  dir: data/demos              # folder with one file per demonstration
  format: parquet              # parquet | csv | libfranka (O_T_EE text logs)
  pattern: null                # glob inside dir; null = by format (*.parquet, *.csv, *.txt)
  sample_rate: 1000.0          # Hz; used by formats without timestamps (libfranka)
  min_samples: 50              # a demonstration with fewer samples is rejected
  quat_norm_tol: 1.0e-2        # |‖q‖ - 1| above this is an error; below, renormalised
  rot_orth_tol: 1.0e-4         # max |RᵀR - I| of a libfranka rotation matrix

# ---------------------------------------------------------------- time alignment
align:
  T: 11.0                      # s, common duration after alignment
  hold: 1.0                    # s, final pose held at the end of [0, T]
  rate: 100.0                  # Hz, uniform grid of the aligned demonstrations
  onset_threshold: 0.05        # fraction of the peak smoothed speed that marks motion
  smoothing: 0.2               # s, width of the speed smoothing window
  overrides: {}                # per demo id: {t0: s, t1: s} replaces the detection

# ---------------------------------------------------------------- log map
logmap:
  chart: mean                  # mean | first | identity: orientation q_ref of the chart

# ---------------------------------------------------------------- GMM-GMR
gmr:
  n_components: 6              # H, Gaussians per mixture
  mode: joint                  # joint: one GMM on (t, x, y, z); per_dim: one 2-D GMM per output (authors' code)
  reg_covar: 1.0e-6            # added to covariance diagonals (scikit-learn's reg_covar)
  n_init: 3                    # EM restarts, best log-likelihood kept
  max_iter: 500
  rate: 1000.0                 # Hz, time grid of the GMR reference (1 kHz as the controller)

# ---------------------------------------------------------------- stiffness indicator
stiffness:
  variant: std                 # std: per-direction standard deviation (paper text); authors: variance, one min/max over directions
  translation: {kmin: 200.0, kmax: 550.0}   # N/m
  rotation: {kmin: 10.0, kmax: 20.0}        # N·m/rad

# ---------------------------------------------------------------- extended DMP
dmp:
  n_basis: 100                 # Gaussian basis functions per dimension
  alpha_x: 4.0                 # canonical system decay: x(T) = exp(-alpha_x)
  alpha: 48.0                  # transformation system gain α (β = α/4, critically damped)
  width_factor: 1.5            # basis width relative to the spacing of centres
  regularization: 1.0e-8       # ridge term of the weight least-squares solve
  amplitude_eps: 1.0e-3        # |g - y0| below this fraction of the demo's range: no goal scaling (pitfall 3)

# ---------------------------------------------------------------- simulated robot and scene
robot:
  ee_frame: panda_hand_tcp     # pinocchio / URDF frame that libfranka's O_T_EE reports
  armature: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]        # kg·m², reflected rotor inertia (URDF has none)
  damping: [1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5]         # N·m·s/rad, joint friction (URDF has almost none)
  timestep: 0.001              # s, physics and control period (1 kHz)
  q_home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785] # rad, IK seed and null-space posture

controller:
  damping: inertia             # inertia: 2ζ√(KΛ) | sqrt2k: √(2K) (paper) | 2sqrtk: 2√K (Franka example)
  zeta: 1.0                    # damping ratio of the inertia rule
  orientation_error: rotvec    # rotvec: 2 log(q_d q̄) | quatvec: vector part of q_d q̄ (Franka example)
  nullspace: {stiffness: 10.0, damping: 2.0}   # N·m/rad, N·m·s/rad
  divergence: {max_position_error: 0.25, max_orientation_error: 1.0}  # m, rad

scene:
  table: {height: 0.0, size: [1.2, 1.4, 0.04], position: [0.5, 0.0]}  # m: top height, full extents, centre x, y
  cup: {radius: 0.04, height: 0.10, wall: 0.003, mass: 0.2}           # m, m, m, kg (a 0.3 l drinking glass)
  cups:                         # m, base centre in the robot base frame
    left: [0.60, 0.26, 0.0]
    middle: [0.75, 0.26, 0.0]
    right: [0.90, 0.26, 0.0]
  bottles:                      # geometry in the end-effector (TCP) frame; bottle axis along +x_ee
    plastic: {mass: 0.25, length: 0.20, radius: 0.035, com: [0.02, 0.0, 0.0], mouth: [0.12, 0.0, 0.0], pour_angle_deg: 75.0}
    glass: {mass: 0.90, length: 0.30, radius: 0.040, com: [0.04, 0.0, 0.0], mouth: [0.19, 0.0, 0.0], pour_angle_deg: 80.0}

# ---------------------------------------------------------------- where outputs go
paths:
  interim: data/interim        # cached intermediates (the role of Snakemake's results/)
  reports: reports             # figures, tables, recordings, report.html
  logs: data/interim/logs      # one log per rule run, and benchmark tsv files
