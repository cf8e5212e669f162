# qp_gaze defaults: every weight, gain, limit, rate and solver setting, in one place.
# Other task files start with `base: default.yaml` and give only what differs.
# World frame: x forward, y left, z up [m]; the eyes are at about (0.095, ±0.045, 1.62) at rest.

robot: ../robots/foveated_head/qp_gaze.yaml   # or an inline mapping (see the README)

limits:                  # narrower than the URDF's, for experiments
  position_rad: {}       # joint: [lower, upper]
  velocity_rad_s: {}     # joint: max speed
  deceleration_rad_s2: {}  # joint: max braking deceleration (below the robot file's)
  stop_margin_rad: 0.002   # every head joint brakes to stop at least this far inside its limits [rad]
                           # (further: its servo_deflection_rad in the robot file, where larger)

controller:
  mode: qp               # qp | pinv | placo
  rate_hz: 100.0         # control rate (the paper: 100 Hz)
  joint_weights: {}      # W: joint → weight (> 0; unlisted: 1). Heavier = moves less.
  qp:
    solver: osqp         # osqp | daqp | proxsuite | boxqp (compiled active set, soft only)
    priority: soft       # soft: weighted sum | strict: secondary tasks inside the gaze optimum
    damping: 1.0e-6      # λ on ‖q̇‖²_W
    eps_abs: 1.0e-7
    eps_rel: 0.0
    max_iter: 4000       # iteration cap of one tick (OSQP, DAQP, boxqp; strict: all its
                         # solves together); a capped solve is a counted fallback. The compiled
                         # soft tick's OSQP costs ≈ 0.25 µs an iteration (≤ 1 ms capped);
                         # strict priority's ≈ 0.4 µs (worst tick ≈ 2–2.5 ms CPU, qp-gaze
                         # bench; 2000 gives up on 0.7 % of hostile ticks, 4000 on 0.2 %)
    proxsuite_max_iter: 20     # proxsuite: outer iterations per solve (≤ 11 used here), of
    proxsuite_max_iter_in: 10  # ... at most this many inner ones each (its defaults, 10 000 ×
                               # 1 500, let a strict stage-2 solve run 6·10⁶ inner iterations:
                               # 10–30 s; capped, ≤ 1.5 ms a tick here)
    polishing: false    # OSQP 1.1 prints a line per solve when polishing finds no active set
                         # (osqp/osqp#785); bounds are enforced by projection either way
    scaling: 0           # OSQP's Ruiz equilibration passes on the box-constrained QPs (soft;
                         # strict stage 1); 0: off — they converge as well without, and
                         # re-scaling after every P update costs ≈ 3 µs a tick (qp-gaze bench).
                         # Strict priority's stage 2 (general constraints) always uses 10.
  pinv:
    damping: 0.05        # λ_max of the damped least squares near singularities
    singular_threshold: 0.01   # σ_min below which damping starts
    scale_to_velocity_limits: true

tasks:                   # <name>: {kind: <kind>, settings…}, summed in this order; kind
                         # defaults to the name. Another task of a kind starts from the
                         # kind's entry here, e.g. posture_eyes: {kind: posture, joints: […]}
  gaze:                  # primary: ẋ = ṙ + kp·(r − x_vm) per eye
    weight: 1.0
    kp: 10.0             # [1/s]
  nodding:               # q̇_pitch = kn·(A·sin(2π f t) − q_pitch)
    mode: "off"          # off | secondary | disturbance
    joint: neck_pitch
    amplitude_rad: 0.3
    frequency_hz: 0.5
    kn: 10.0             # [1/s]
    weight: 0.01
  joint_limits:          # paper III-C retreat beyond threshold·half-range
    enabled: false
    weight: 0.01
    ka: 20.0             # [1/s] (5 is too weak to hold the 0.2 rad head-pitch limit)
    threshold: 0.9
  teleop:                # commanded null-space velocities (the paper's Wiimote)
    weight: 0.01
    joints: [neck_pitch, neck_roll, neck_yaw]
    velocity_rad_s: [0.0, 0.0, 0.0]
  posture:               # drift back to the rest pose
    weight: 1.0e-4
    gain: 1.0            # [1/s]
    joints: all          # all (every head joint) or a list
  eye_centring:          # eyes towards the middle of their range: the neck takes over a shift
    weight: 0.05
    gain: 2.0            # [1/s]
    joints: []           # the eye joints, e.g. [eye_tilt, left_eye_pan, right_eye_pan]; []: off
  eye_head:              # eye–head coordination over the robot's eye_joints: during a saccade
    weight: 0.0          # the neck holds (the eyes make the shift), then the eyes centre and
    neck_time_s: 0.4     # the neck takes over with this time constant [s]; 0 weight: off
    ramp_s: 0.15         # the take-over fades in over this long after a saccade [s]
  blocking:              # joints held still (hard bounds q̇ = 0), e.g. [eyes] or [neck] or joint
    joints: []           # names; the API and the demo block and release at run time

  vor:                   # vestibulo-ocular reflex: ṙ += gain·(−v − ω × r), the base twist
    enabled: false       # (v, ω) from the IMU as the gaze task's feed-forward (moving base)
    gain: 1.0            # 1: cancel the base motion; 0: the visual loop alone
    translation: true    # also the base's linear velocity (false: the rotational VOR only)

scenario:                # target motion, world frame [m]
  kind: static           # static | sinusoid | waypoints | steps
  position_m: [1.0, 0.15, 1.50]
  amplitude_m: [0.0, 0.0, 0.0]
  frequency_hz: 0.0
  points_m: []
  times_s: []
  dwell_s: 1.0
  occlusion_s: []        # [start, end]: an occluder stands between the eyes and the target
  commands: []           # timed gaze commands, e.g. {t_s: 1.0, look_at_pixel: {camera: left_wide,
                         # uv_px: [400, 260], depth_m: 1.2}}; look_at_point_m, look_at_stereo_pixels
                         # ({left_px, right_px}), track: true, block / release: [joints | eyes | neck]

perception:             # how the controller learns r, ṙ
  mode: truth            # truth | projected | rendered
  rate_hz: 60.0          # vision rate (the paper: 60 Hz)
  pixel_noise_px: 0.0    # projected mode: Gaussian σ per image coordinate [px]
  hsv_low: [340.0, 0.5, 0.2]    # rendered mode: target colour, H [deg] (wraps at 360), S, V [0–1]
  hsv_high: [20.0, 1.0, 1.0]
  min_blob_px: 3         # smaller blobs are "not seen"
  filter:                # constant-velocity Kalman filter on the triangulated point
    accel_sigma_m_s2: 2.0   # white-acceleration σ [m/s²]: lower = smoother ṙ, slower to follow
    meas_sigma_m: 0.002     # floor of a measured point's σ per axis [m]
    pixel_sigma_px: 0.25    # σ of a wide pixel [px]: the stereo noise, σ_depth ∝ depth²·σ/(f·B)
  jump_deg: 1.0          # a frame this far from the filter's prediction (seen from the eyes)
                         # restarts the filter: a target jump, not a fast target
  hold_s: 0.2            # target lost: hold the last estimate,
  predict_s: 0.5         # then extrapolate this long, then return to rest
  foveal: false          # also find the target in the narrow images and, once both see it,
                         # triangulate with them (not in the paper; README: foveal perception)
  foveal_max_depth_m: 10.0   # … while their rays meet within this depth [m]; beyond: wide

model_errors:            # perturb the simulated head (MuJoCo) vs the controller's model
  link_offset_mm: 0.0
  joint_offset_deg: 0.0
  camera_mount_deg: 0.0
  focal_pct: 0.0         # every camera's focal length off by up to ± this [%]
  principal_px: 0.0      # and its principal point by up to ± this per axis [px]
  seed: 0

calibration: null        # a calibration.yaml of `qp-gaze calibrate` (relative to this file):
                         # the controller's model applies it; the simulated head stays as it is

base_motion:             # the head's base (MuJoCo sim only): fixed | sinusoids | walking
  kind: fixed
  axes: {}               # sinusoids: axis (x y z [m], yaw pitch roll [rad]) →
                         #   {amplitude, frequency_hz, phase_rad}
  walking:               # preset: sway y and roll at step_hz/2, bob z at step_hz, yaw at step_hz/2
    step_hz: 1.8
    sway_m: 0.03
    bob_m: 0.02
    yaw_rad: 0.05
    roll_rad: 0.02
  compensate_acceleration: true  # the servos cancel the base's linear acceleration as they
                         #   cancel gravity (from the specific force; qp_gaze/sim/base_motion.py)

imu:                     # on the base, at its origin, axes of the base frame
  gyro_noise_rad_s: 0.0  # white noise σ per reading
  gyro_bias_rad_s: [0.0, 0.0, 0.0]
  accel_noise_m_s2: 0.0
  velocity_noise_m_s: 0.0  # the base's linear velocity (the robot's state estimate)
  latency_s: 0.0         # every reading is this old
  compensate_latency: false  # the loop extrapolates the twist over latency_s (from the last
                         #   two readings; amplifies the noise by latency/tick)

sim:
  kind: kinematic        # kinematic | mujoco
  physics_hz: 500.0      # MuJoCo rate; a whole multiple of controller.rate_hz
  initial: {}            # joint → start value; unlisted: rest pose

run:
  duration_s: 5.0
  settle_s: 2.0          # metrics after this time (steady state)
  seed: 0

ros2:                    # the head as a ROS 2 robot over DDS (docs/ros2.md): qp-gaze robot, and
                         # qp-gaze run --robot ros2
  domain_id: null        # DDS domain; null: $ROS_DOMAIN_ID (0 if unset), as in ROS 2
  namespace: ""          # prefix of every topic, e.g. /head1 (topics then /head1/joint_states …)
  command_topic: /head_controller/joint_trajectory   # trajectory_msgs/JointTrajectory
  status_rate_hz: 10.0   # /diagnostics of the robot and of the controller
  robot:                 # qp-gaze robot: the MuJoCo head of this file, in real time
    joint_state_rate_hz: 100.0   # /joint_states and /clock; sim.physics_hz must be a multiple
    images: true         # the wide cameras as Image + CameraInfo at perception.rate_hz
    watchdog_s: 0.05     # no command this long: hold (set-point = measured, velocity 0)
    takeover_s: 0.5      # another controller's commands are refused until the one in
                         # command has been silent this long
  controller:            # qp-gaze run --robot ros2
    stale_s: 0.1         # newest joint state older than this, or not finite: stop commanding
    robot_timeout_s: 10.0     # no valid joint state this long: exit with code 3
    connect_timeout_s: 30.0   # wait this long for the robot's first joint state
    target_timeout_s: 1.0     # a point on /gaze/target is the target this long
saccades:                # qp_gaze/behaviour/saccades.py: a jump of the target beyond the
  enabled: false         # activation angle (seen from the eyes) moves the gaze reference on a
  activation_deg: 2.0    # minimum-jerk path; smooth pursuit below it
  inhibition_s: 0.2      # no new saccade this long after one ended
  duration_base_s: 0.021       # main sequence T = 21 ms + 2.2 ms/deg · A (Carpenter 1988),
  duration_per_deg_s: 0.0022   # slowed where the eyes would pass speed_fraction of their limit
  speed_fraction: 0.9

events:                  # qp_gaze/behaviour/events.py (events.jsonl of qp-gaze run)
  onset_deg: 1.0         # motion onset: gaze error above this [deg] or a joint faster than
  onset_speed_rad_s: 0.05
  done_deg: 0.2          # motion done: error ≤ done_deg and every joint slower than
  done_speed_rad_s: 0.02 # done_speed_rad_s, for done_hold_s
  done_hold_s: 0.1
  limit_margin_rad: 0.01 # a joint this close to a limit has reached it
