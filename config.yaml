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
  onset_threshold: 0.05        # fraction of (peak - rest level) of the smoothed speeds above the rest level that marks motion
  smoothing: 0.2               # s, width of the speed smoothing window
  overrides: {}                # per demo id: {t0: s, t1: s} replaces the detection (raw time of the demo)
  median_window: 0.05          # s, median filter on the velocities before the smoothing (removes spikes)
  max_gap: 0.5                 # s, still spells shorter than this inside a motion are bridged
  outlier_factor: 50.0         # a jump > factor x median step (and > the minimums below) marks an isolated outlier sample
  outlier_min_jump: 0.005      # m, smallest position jump of an outlier sample
  outlier_min_angle: 0.02      # rad, smallest rotation jump of an outlier sample
  position_interp: linear      # linear | cubic: interpolation of positions onto the grid
  min_speed: 0.005             # m/s, floor of the linear-speed threshold (a channel peaking below it is ignored)
  min_angular_speed: 0.02      # rad/s, floor of the angular-speed threshold
  max_demo_ratio: 3.0          # a demo whose motion duration or peak (angular) speed differs from the others' median by more than this factor is rejected (kept with a warning if align.overrides gives its interval)

# ---------------------------------------------------------------- log map
logmap:
  chart: mean                  # mean | first | identity: orientation q_ref of the chart

# ---------------------------------------------------------------- GMM-GMR
gmr:
  n_components: 6              # H, Gaussians per mixture
  mode: joint                  # joint: one GMM on (t, x, y, z); per_dim: one 2-D GMM per output (authors' code)
  reg_covar: 1.0e-6            # added to covariance diagonals, in units of each column's variance (EM runs on standardised columns)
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
  regularization: 1.0e-8       # ridge term of the weight least-squares solve, relative to the mean diagonal of ΦᵀΦ
  amplitude_eps: 0.1           # |g - y0| <= this fraction of the demo's range: fixed amplitude scaling, not g - y0 (pitfall 3)

# ---------------------------------------------------------------- simulated robot and scene
robot:
  ee_frame: panda_hand_tcp     # pinocchio / URDF frame that libfranka's O_T_EE reports
  armature: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]        # kg·m², reflected rotor inertia (URDF has none)
  damping: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]         # N·m·s/rad, extra viscous joint damping; 0: robot.friction (identified) is the joints' whole friction
  timestep: 0.001              # s, physics and control period (1 kHz)
  q_home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785] # rad, IK seed and null-space posture
  finger_opening: 0.035        # m per finger, locked in both models (≈ bottle radius; max 0.04)
  integrator: implicitfast     # MuJoCo integrator: implicitfast (joint damping implicit) | euler | implicit | rk4
  self_collision: srdf         # srdf: SRDF disabled pairs excluded | off: no robot self-contacts | all
  friction:                    # joint friction, unknown to the controller (vicdmp.sim.scene.joint_friction)
    # τ_f(q̇) = φ1/(1+exp(−φ2(q̇+φ3))) − φ1/(1+exp(−φ2·φ3)) per joint, a passive torque every step.
    # Source: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic identification
    # of the Franka Emika Panda robot with retrieval of feasible parameters using penalty-based
    # optimization", IEEE RA-L 4(4), 2019; values of the authors' model (github
    # marcocognetti/FrankaEmikaPandaDynModel, matlab/dyn_model_panda/get_FrictionTorque.m).
    phi1: [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489]            # N·m
    phi2: [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336]                   # s/rad
    phi3: [0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526]   # rad/s
    # Dry friction at rest (MuJoCo frictionloss), one level per joint group (joints 1-4, the large
    # drives; joints 5-7, the wrist): the only values fitted to the real execution in
    # ../shared/demos/franka-executions (README "Sim-to-real").
    frictionloss: [1.6, 1.6, 1.6, 1.6, 0.6, 0.6, 0.6]  # N·m
    solimp: [0.99, 0.999, 0.001]  # MuJoCo solimp of the frictionloss constraint: near-hard, a joint held below its level does not creep

controller:
  profile: franka              # conventions (an entry of profiles); a key set here or in a scenario overrides it
  profiles:
    # Franka's Cartesian impedance example (franka_ros, cartesian_impedance_example_controller.cpp).
    franka:
      damping: 2sqrtk          # inertia: 2ζ√(KΛ) | sqrt2k: √(2K) (paper) | 2sqrtk: 2√K (Franka example)
      orientation_error: quatvec  # rotvec: 2 log(q_d q̄) | quatvec: vector part of q_d q̄ (Franka example)
      damped_velocity: absolute   # error: V_d − J q̇ | absolute: −J q̇ (Franka example)
      torque_rate_limit: 1000.0   # N·m/s, largest change of a commanded torque (1 N·m per ms, Franka example); null: off
      nullspace_projector: kinematic  # dynamic: I − JᵀΛJM⁻¹ (dynamically consistent) | kinematic: I − Jᵀ(JJᵀ)⁻¹J (Franka example)
    # The ideal controller (ablation): modal damping, rotation-vector error, twist error, no rate limit.
    ideal:
      damping: inertia
      orientation_error: rotvec
      damped_velocity: error
      torque_rate_limit: null
      nullspace_projector: dynamic
  zeta: 1.0                    # damping ratio of the inertia rule
  nullspace: {stiffness: 10.0, damping: 2.0, limit_margin: 0.3, limit_stiffness: 100.0}  # N·m/rad, N·m·s/rad; joint-limit avoidance: band (rad) inside each limit, N·m/rad
  divergence: {max_position_error: 0.25, max_orientation_error: 1.0}  # m, rad
  dynamics_update_every: 10    # steps between refreshes of M⁻¹, Λ, null-space projector, inertia-rule D (1 = every step)
  # Energy tank (Ferraguti, Secchi & Fantuzzi, ICRA 2013), J: stores the damping's dissipation ėᵀDė up to
  # `max`, pays each stiffness increase ½ eᵀΔKe; an increase that would take it below `min` is refused.
  # Design values (the paper leaves them to the designer); a scenario switches it on with controller: {tank: {enabled: true}}.
  tank: {enabled: false, initial: 0.05, max: 0.5, min: 0.001}

scene:
  gravity: 9.81                # m/s², magnitude of gravity (-z) for the MuJoCo scene, the liquid and the payload stiffness (MuJoCo's default)
  table: {height: 0.397, size: [0.5, 0.9, 0.04], position: [0.75, 0.32]}  # m: top height, full extents, centre x, y (a table in front of the robot; the cups' rims 0.07 m below the mouth at the authors' TCP goals)
  cup: {radius: 0.04, height: 0.10, wall: 0.003, mass: 0.2, n_walls: 16, free: true, sleep_tolerance: 1.0e-3}  # m, m, m, kg (a 0.3 l drinking glass); wall boxes in the ring
  # free: true puts the cups on free joints, standing on the table: a bottle or arm pushed into one shoves or tips it, as a
  # real glass (a static cup is an immovable wall: a forearm pushing the bottle against it can squeeze the arm into a joint
  # limit); false: static (fused into the world). sleep_tolerance: m/s, a free cup whose velocities stay below it for 10
  # steps sleeps (MuJoCo's sleeping islands: out of the pipeline with its table contacts, woken by any touch), so a resting
  # free cup costs about what a static one does (README, The scene); null: never sleeps (its table contacts every step)
  cups:                         # m, base centre in the robot base frame: where the real pours' liquid landed (benchmarks/real_pours.py, the pour model below on the recorded poses; tests/test_scene.py)
    left: [0.613, 0.519, 0.397]    # the demonstrations' mean pour moved to the authors' E2 goal (0.706, 0.374, 0.585) less the E1 execution's lag at rest
    middle: [0.748, 0.286, 0.397]   # mean landing of the kinesthetic demonstrations (mean goal (0.769, 0.132, 0.577))
    right: [0.797, 0.027, 0.397]    # mean landing of the real E1 execution (commanded goal (0.796, -0.129, 0.561), achieved (0.771, -0.125, 0.553))
  bottles:                      # geometry in the end-effector (TCP) frame; bottle axis along +x_ee
    # kg, m, m, m, m; mass: bottle and liquid (the paper's 0.25 kg plastic and 0.9 kg glass bottles); radius: of the body;
    # capacity_ml / fill_ml: volume the bottle holds / ml of liquid at the start; pour_angle_deg: tilt from upright at
    # which the surface of fill_ml reaches the mouth, COMPUTED (vicdmp.sim.pour.pour_angle: a cylinder of the radius
    # holding capacity_ml, the mouth on its axis; tests/test_outcome.py checks these values), not chosen; mouth_radius:
    # m, inner radius of the neck. The paper gives the masses only. plastic: a 0.33 l PET bottle (58 mm body; PET 28 mm
    # PCO 1881 finish, bore 21.7 mm) with 0.23 l of water (0.25 kg less ~20 g of PET); of the standard sizes the largest in
    # which 0.23 l reaches the mouth at the lowest tilt a real demonstration held while pouring (84.5°, demo 0; 0.4 l: 86.4°,
    # 0.5 l: 91.6°). glass: a 0.75 l wine bottle (75 mm body, ~0.5 kg of glass, 18.5 mm bore of the CETIE cork-mouth
    # standard) with 0.4 l (0.9 kg).
    plastic: {mass: 0.25, length: 0.20, radius: 0.029, com: [0.02, 0.0, 0.0], mouth: [0.12, 0.0, 0.0], capacity_ml: 330.0, fill_ml: 230.0, pour_angle_deg: 81.52, mouth_radius: 0.0109}
    glass: {mass: 0.90, length: 0.30, radius: 0.0375, com: [0.04, 0.0, 0.0], mouth: [0.19, 0.0, 0.0], capacity_ml: 750.0, fill_ml: 400.0, pour_angle_deg: 88.67, mouth_radius: 0.00925}
  liquid:                       # pour model of vicdmp.sim.pour (ballistic parcels from the mouth, no drag)
    exit_speed: null            # m/s along the bottle axis; null = Torricelli sqrt(2 g h), h = ℓ (cos θ_pour − cos θ) + (V − V_fill)/(2 r L) the head over the mouth, ℓ = |mouth − com|

# ---------------------------------------------------------------- sim-to-real (rule sim_vs_real)
sim_vs_real:                   # a real execution replayed in the simulator; the rule runs only where dir exists
  dir: ../shared/demos/franka-executions   # read-only real data (README there)
  reference: reference_pose_e1.txt         # 7 rows x y z qx qy qz qw at 1 kHz (the commanded pose)
  executed: executed_pose_k550_r20.txt     # measured O_T_EE (libfranka text log, 1 kHz, last pose held)
  stiffness: [550.0, 550.0, 550.0, 20.0, 20.0, 20.0]  # N/m ×3, N·m/rad ×3: the execution's constant stiffness
  bottle: plastic              # scene.bottles entry held (0.25 kg bottle with water)
  windows: [[0.0, 4.0], [4.0, 11.0], [11.0, 15.0]]  # s, windows of the mean errors (11-15 s: the arm at rest)

# ---------------------------------------------------------------- rerun recordings (vicdmp.report.recording)
recording:
  rate_hz: 50.0                 # Hz, viewer rate of body poses, stiffness ellipsoids, liquid and time series
  stiffness_scale: 2.0e-4       # m per N/m, half-size of the translational stiffness ellipsoid (550 N/m -> 11 cm; stated in the 3-D view's name)

# ---------------------------------------------------------------- where outputs go
paths:
  interim: data/interim        # cached intermediates (the role of Snakemake's results/)
  reports: reports             # figures, tables, recordings, report.html
  logs: data/interim/logs      # one log per rule run, and benchmark tsv files

# ---------------------------------------------------------------- experiments (METHOD.md §7)
# A scenario is one (cup, bottle, stiffness mode); each runs `trials` seeded trials.
# Stiffness modes: learned (the skill's profile), constant values per group,
# `generalized` (the stiffness DMP run to new start/goal values), `payload`
# (stiffness goals computed from the bottle's weight and the cup opening).
experiments:
  trials: 20                   # seeded trials per scenario (success rates with Wilson 95 % intervals)
  selected: null               # scenario names to run (a subset for a quick look); null = all
  hold: 1.0                    # s simulated after the DMP's end (settling, final pour)
  k_limits:                    # hardware bounds the generated stiffness is clamped to
    translation: [50.0, 3000.0]  # N/m
    rotation: [2.0, 300.0]       # N·m/rad
  variation:                   # drawn per trial from (seed, scenario, trial); ± = uniform in [-x, x]
    cup_shift: 0.01            # m, ± shift of each cup's x and y from scene.cups (placement; the robot aims at the nominal cup)
    q_init_std: 0.02           # rad, std of the offset of each initial joint angle (a coarse start, not a precise joint move)
    mass_rel: 0.10             # ± relative change of the bottle mass (unknown payload, liquid)
    com_shift: 0.01            # m, ± shift of the bottle's centre of mass along its axis
    fill_rel: 0.10             # ± relative change of the fill volume (scene.bottles.*.fill_ml)
    # White noise on the measured TCP pose: the Panda's own level, the std of the measured O_T_EE at rest in
    # ../shared/demos/franka-executions (12-15 s, minus a 51 ms moving mean): 0.6-1.9 µm, 4-16 µrad per axis.
    position_noise: 2.0e-6     # m
    orientation_noise: 2.0e-5  # rad
  success:                     # graded criterion of a pour (vicdmp.report.criterion.pour_success; README "When a pour succeeds")
    spill_tolerance: 0.05      # largest share of the poured volume outside the target cup that still succeeds
    contact_force_max: 0.75    # N, largest bottle-cup or bottle-table force that still succeeds: below the push at the
                               # rim, m g r / h = 0.2 kg * 9.81 * 0.04 m / 0.10 m = 0.78 N, that tips an empty scene.cup
    sensitivity:               # thresholds of reports/tables/sensitivity.csv (success rate of every pair)
      spill_tolerance: [0.0, 0.01, 0.02, 0.05, 0.10]   # 0 with force 0: the all-or-nothing rule (no parcel outside, no touch)
      contact_force_max: [0.0, 0.75, 2.0, 5.0, 10.0, 20.0]   # N (0: any touch fails)
  max_sim_time: null           # s; truncates every episode (tests, quick looks); null = the whole skill + hold
  q_seed: null                 # rad, IK seed of the start pose and so the posture the null space holds; null = robot.q_home, the branch of Franka's ready pose that the real E1 execution's replay reproduces (README "The pour, checked against the real pours")
  record_all_trials: false     # true: a rerun recording of every trial; false: of each scenario's first trial (≈ 1.4 MB each)
  log_dtype: float32           # float32 | float64: stored precision of the per-rollout logs' float columns (t stays float64); outcomes use the full float64 log
  reference_cup: middle        # the cup the demonstrations poured into (sets the mouth height of the goal)
  reference_bottle: plastic    # the bottle held in the demonstrations
  goal_clearance: 0.01         # m, least clearance of the bottle tipping into a cup's goal pose from every cup and the table; the mouth is lifted above the learned height until it holds (vicdmp.sim.scenario.clear_goal_pose): a cup's unannounced shift, variation.cup_shift; the taught pose (reference_cup, reference_bottle) is kept as taught
  phases:                      # s on the skill's timeline; METHOD.md §7: compliant reach ~first 4 s, stiff pour later
    reach: [0.0, 4.0]
    pour: [7.0, null]
  payload:                     # mode `payload`: tolerances the stiffness must meet
    sag_fraction: 0.25         # static sag m·g/K ≤ this fraction of the cup's inner radius
  push:                        # the push test (scenarios with a base and a perturbation; vicdmp.report.push)
    tolerance: 0.005           # m, deviation from the unperturbed rollout counted as recovered
    confidence: 0.95           # of the bootstrap intervals over trials
  scenarios:
    e1_trans200:   {experiment: E1, sweep: translation, cup: right, bottle: plastic, stiffness: {mode: constant, translation: 200.0, rotation: 20.0}}
    e1_trans550:   {experiment: E1, sweep: translation, cup: right, bottle: plastic, stiffness: {mode: constant, translation: 550.0, rotation: 20.0}}
    e1_translearn: {experiment: E1, sweep: translation, cup: right, bottle: plastic, stiffness: {mode: learned, translation: learned, rotation: 20.0}}
    e1_rot10:      {experiment: E1, sweep: rotation, cup: right, bottle: plastic, stiffness: {mode: constant, translation: 550.0, rotation: 10.0}}
    e1_rot20:      {experiment: E1, sweep: rotation, cup: right, bottle: plastic, stiffness: {mode: constant, translation: 550.0, rotation: 20.0}}
    e1_rotlearn:   {experiment: E1, sweep: rotation, cup: right, bottle: plastic, stiffness: {mode: learned, translation: 550.0, rotation: learned}}
    e2_left:       {experiment: E2, cup: left, bottle: plastic, stiffness: {mode: learned}}
    e2_middle:     {experiment: E2, cup: middle, bottle: plastic, stiffness: {mode: learned}}
    e2_right:      {experiment: E2, cup: right, bottle: plastic, stiffness: {mode: learned}}
    # The same with the DMP's forcing terms not rescaled by the new goal (goal_scaling: none).
    e2_left_shape:  {experiment: E2, cup: left, bottle: plastic, goal_scaling: none, stiffness: {mode: learned}}
    e2_right_shape: {experiment: E2, cup: right, bottle: plastic, goal_scaling: none, stiffness: {mode: learned}}
    # Spatial scaling: one rotation and one uniform scale map the learned start->goal vector onto the new one.
    e2_left_spatial:  {experiment: E2, cup: left, bottle: plastic, goal_scaling: spatial, stiffness: {mode: learned}}
    e2_right_spatial: {experiment: E2, cup: right, bottle: plastic, goal_scaling: spatial, stiffness: {mode: learned}}
    e3_left_water:     {experiment: E3, cup: left, bottle: glass, stiffness: {mode: learned}}
    e3_middle_water:   {experiment: E3, cup: middle, bottle: glass, stiffness: {mode: learned}}
    e3_right_water:    {experiment: E3, cup: right, bottle: glass, stiffness: {mode: learned}}
    e3_left_authors:   {experiment: E3, cup: left, bottle: glass, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_middle_authors: {experiment: E3, cup: middle, bottle: glass, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_right_authors:  {experiment: E3, cup: right, bottle: glass, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_left_payload:   {experiment: E3, cup: left, bottle: glass, stiffness: {mode: payload}}
    e3_middle_payload: {experiment: E3, cup: middle, bottle: glass, stiffness: {mode: payload}}
    e3_right_payload:  {experiment: E3, cup: right, bottle: glass, stiffness: {mode: payload}}
    # E3 again with the DMP's forcing terms not rescaled by the new goals (goal_scaling: none).
    e3_left_water_shape:     {experiment: E3, cup: left, bottle: glass, goal_scaling: none, stiffness: {mode: learned}}
    e3_middle_water_shape:   {experiment: E3, cup: middle, bottle: glass, goal_scaling: none, stiffness: {mode: learned}}
    e3_right_water_shape:    {experiment: E3, cup: right, bottle: glass, goal_scaling: none, stiffness: {mode: learned}}
    e3_left_authors_shape:   {experiment: E3, cup: left, bottle: glass, goal_scaling: none, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_middle_authors_shape: {experiment: E3, cup: middle, bottle: glass, goal_scaling: none, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_right_authors_shape:  {experiment: E3, cup: right, bottle: glass, goal_scaling: none, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_left_payload_shape:   {experiment: E3, cup: left, bottle: glass, goal_scaling: none, stiffness: {mode: payload}}
    e3_middle_payload_shape: {experiment: E3, cup: middle, bottle: glass, goal_scaling: none, stiffness: {mode: payload}}
    e3_right_payload_shape:  {experiment: E3, cup: right, bottle: glass, goal_scaling: none, stiffness: {mode: payload}}
    # The authors' stiffness with the profile mapped onto its new range (stiffness_scaling: range), pose scaled spatially.
    e3_left_authors_range:   {experiment: E3, cup: left, bottle: glass, goal_scaling: spatial, stiffness_scaling: range, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_middle_authors_range: {experiment: E3, cup: middle, bottle: glass, goal_scaling: spatial, stiffness_scaling: range, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    e3_right_authors_range:  {experiment: E3, cup: right, bottle: glass, goal_scaling: spatial, stiffness_scaling: range, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    # Stability of each damping rule (METHOD.md §6) on the pouring rollout with both bottles.
    damp_inertia_plastic: {experiment: damping, cup: middle, bottle: plastic, stiffness: {mode: learned}, controller: {damping: inertia}}
    damp_sqrt2k_plastic:  {experiment: damping, cup: middle, bottle: plastic, stiffness: {mode: learned}, controller: {damping: sqrt2k}}
    damp_2sqrtk_plastic:  {experiment: damping, cup: middle, bottle: plastic, stiffness: {mode: learned}, controller: {damping: 2sqrtk}}
    damp_inertia_glass:   {experiment: damping, cup: middle, bottle: glass, stiffness: {mode: learned}, controller: {damping: inertia}}
    damp_sqrt2k_glass:    {experiment: damping, cup: middle, bottle: glass, stiffness: {mode: learned}, controller: {damping: sqrt2k}}
    damp_2sqrtk_glass:    {experiment: damping, cup: middle, bottle: glass, stiffness: {mode: learned}, controller: {damping: 2sqrtk}}
    # The push test (vicdmp.sim.perturbation): trial N of a pushed scenario is trial N of its `base` plus the push.
    # Profiles: learned (e2_middle), constant 200 and 550 N/m (e1_trans200/550), the authors' generalized one, and
    # the learned one under the energy tank. Pushes: a 30 N, 0.3 s force at the TCP along +x, the row of cups (a person
    # shoving the arm; below the 140 N ISO/TS 15066 Table A.2 permits on the hand quasi-statically), during the reach
    # (2 s) and the pour (8 s; the bottle pours from 7.0 s on); a forearm sweeping through the reach path: a capsule of radius 0.04 m, length 0.26 m
    # (forearm length ≈ 0.146 × body height 1.78 m, Winter, Biomechanics and Motor Control of Human Movement,
    # 4th ed. 2009, Fig. 4.1), upright, moving at 0.5 m/s along -y through the point 0.2 m above the reference TCP
    # at 2 s (it strikes the bottle and the hand; through the TCP itself it drags the arm off its path), and during
    # the pour along +x, 6 cm along the bottle from the TCP and 0.185 m above it: it grazes the top of the bottle.
    push_base_authors: {experiment: push, cup: middle, bottle: plastic, stiffness: {mode: generalized, start: [600, 600, 800, 30, 20, 20], goal: [800, 800, 1000, 40, 30, 30]}}
    push_reach_learned:      {experiment: push, base: e2_middle, perturbation: &push_reach {kind: force, name: reach TCP push, at: tcp, magnitude: 30.0, direction: [1, 0, 0], start: 2.0, duration: 0.3}}
    push_reach_200:          {experiment: push, base: e1_trans200, perturbation: *push_reach}
    push_reach_550:          {experiment: push, base: e1_trans550, perturbation: *push_reach}
    push_reach_authors:      {experiment: push, base: push_base_authors, perturbation: *push_reach}
    push_reach_learned_tank: {experiment: push, base: e2_middle, controller: {tank: {enabled: true}}, perturbation: *push_reach}
    push_pour_learned:       {experiment: push, base: e2_middle, perturbation: &push_pour {kind: force, name: pour TCP push, at: tcp, magnitude: 30.0, direction: [1, 0, 0], start: 8.0, duration: 0.3}}
    push_pour_200:           {experiment: push, base: e1_trans200, perturbation: *push_pour}
    push_pour_550:           {experiment: push, base: e1_trans550, perturbation: *push_pour}
    push_pour_authors:       {experiment: push, base: push_base_authors, perturbation: *push_pour}
    push_pour_learned_tank:  {experiment: push, base: e2_middle, controller: {tank: {enabled: true}}, perturbation: *push_pour}
    arm_reach_learned:       {experiment: push, base: e2_middle, perturbation: &arm_reach {kind: body, name: reach forearm sweep, radius: 0.04, length: 0.26, axis: [0, 0, 1], direction: [0, -1, 0], speed: 0.5, time: 2.0, travel: 0.6, offset: [0, 0, 0.2]}}
    arm_reach_200:           {experiment: push, base: e1_trans200, perturbation: *arm_reach}
    arm_reach_550:           {experiment: push, base: e1_trans550, perturbation: *arm_reach}
    arm_reach_authors:       {experiment: push, base: push_base_authors, perturbation: *arm_reach}
    arm_reach_learned_tank:  {experiment: push, base: e2_middle, controller: {tank: {enabled: true}}, perturbation: *arm_reach}
    arm_pour_learned:        {experiment: push, base: e2_middle, perturbation: &arm_pour {kind: body, name: pour forearm sweep, radius: 0.04, length: 0.26, axis: [0, 0, 1], direction: [1, 0, 0], speed: 0.5, time: 8.5, travel: 0.6, offset: [0, 0.06, 0.185]}}
    arm_pour_200:            {experiment: push, base: e1_trans200, perturbation: *arm_pour}
    arm_pour_550:            {experiment: push, base: e1_trans550, perturbation: *arm_pour}
    arm_pour_authors:        {experiment: push, base: push_base_authors, perturbation: *arm_pour}
    arm_pour_learned_tank:   {experiment: push, base: e2_middle, controller: {tank: {enabled: true}}, perturbation: *arm_pour}

# ---------------------------------------------------------------- synthetic demonstrations (vicdmp generate-demos)
generate:
  # Defaults matched to the statistics of the real recordings in ../shared/demos/franka-pouring
  # (vicdmp.demos.stats; tests/test_demostats.py compares data/demos with them).
  n_demos: 8                   # demonstrations written to demos.dir (demo_00.parquet, ...)
  sample_rate: 500.0           # Hz, pose samples per second
  duration: [6.0, 9.6]         # s, range of the motion's duration (uniform draw per demo; real: 5.7-9.5)
  idle_start: [0.05, 0.6]      # s, range of the rest before the motion (real: 0.2-1.25)
  idle_end: [0.05, 1.8]        # s, range of the rest after it (real: 0-3.0)
  start_position: [0.43, 0.0, 0.78]                 # m, nominal start of the TCP (as on the real robot)
  start_quat: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]  # (w, x, y, z): TCP x up, TCP z along base +x (180° from base)
  start_std: [0.045, 0.015, 0.02]  # m, per-axis std of the start position (the teacher picks the bottle up anywhere)
  via_std: [0.05, 0.06, 0.035]  # m, per-axis std of the via deviation mid-reach (spread while reaching)
  goal_std: 0.006              # m, per-axis std of the teacher's aim point on the cup (spread at the cup)
  onset_blend: 0.3             # s, hand-led to mouth-led blend after the pour onset
  reach_fraction: [0.50, 0.55] # share of the motion's duration taken by the reach's yaw and first tilt
  settle_fraction: [0.62, 0.68]  # share of the motion by which the hand has arrived where it holds the bottle at the pour onset
  pour_start: [0.62, 0.64]     # share of the motion at which the last, slow pouring rotation starts
  peak_shift: [0.1, 0.35]      # κ of the reach's time warp τ + κτ(1-τ): > 0 puts the speed peak before mid-movement
  pour_peak_shift: 0.2         # κ of the pouring rotation, the same in every demonstration (a consistent pour)
  yaw_deg: 6.2                 # deg, turn about the TCP x axis (vertical at the start) during the reach
  pitch_deg: 18.3              # deg, the hand pitches down about base y during the reach
  pitch_fraction: 0.6          # share of the reach's duration the pitch takes
  tilt_reach_deg: 20.0         # deg of the pouring rotation done during the reach (real: ~20°)
  tilt_settle_deg: 55.0        # deg of it reached when the hand has settled (short of the pour angle)
  pour_angle_deg: 97.0         # deg, total rotation about the TCP z axis; with pitch and yaw the real recordings' mean final orientation (bottle axis 94.7° from upright, toward +y)
  orientation_std_deg: {start: 1.0, mid: 5.0, goal: 0.7}   # deg, per-axis std of the orientation deviation
  orientation_window: [0.05, 0.62]  # share of the motion over which the deviation goes from its start to its goal value (mid bump between); fixed during the pour
  bottle: plastic              # scene.bottles entry held (its mouth offset places the final pose)
  cup: middle                  # scene.cups entry poured into
  mouth_clearance: 0.07        # m, mouth height above the cup rim while pouring (> bottle radius: the body reaches the mouth)
  noise_position: 1.0e-4       # m, std of white sensor noise per axis
  noise_orientation_deg: 0.05  # deg, std of white orientation noise per axis
  drift_position: 1.0e-4       # m/√s, Brownian drift of the position (visible while idle)
  drift_orientation_deg: 0.02  # deg/√s, Brownian drift of the orientation
  feasibility: {check: true, rate: 20.0, max_speed_fraction: 1.0, min_limit_margin: 0.05, posture_gain: 0.5, q_seed: null}  # IK check: Hz, share of joint velocity limits, rad, null-space pull toward the start posture per iteration, IK seed of the first pose (rad; null = robot.q_home, the posture the experiments start from)
