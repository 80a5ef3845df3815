# wheelassist configuration: the built-in defaults, annotated. Generated from the
# parameter declarations (make docs writes config/default.yaml); the package carries
# it and `wheelassist default-config` prints it. A chair's configuration starts as
#   wheelassist default-config > /etc/wheelassist/config.yaml
# with the limits its clinician chose set in it; `wheelassist run` reads that file and
# never falls back to these defaults. Check it with
#   wheelassist check-config /etc/wheelassist/config.yaml
# Every key is optional (its default is shown); ranges are enforced at load.
# Override any key on the command line with --set section.key=value.

vehicle:
  track_m: 0.5  # distance between the drive wheels' contact points (l); [0.2, 1.5] m
  wheel_radius_m: 0.133  # nominal drive wheel radius (R, R_v in the paper); [0.05, 0.5] m
  left_radius_multiplier: 1.0  # calibration: effective left radius / nominal radius; [0.8, 1.2]
  right_radius_multiplier: 1.0  # calibration: effective right radius / nominal radius; [0.8, 1.2]
  motor_time_constant_s: 0.1  # first-order time constant of the wheel motors; [0.005, 1] s

controller:
  preset: "default"  # paper | default | remark1: the base parameter set
  assist_at_start: true  # assistance engaged at power-up (button bit 0 toggles)
  # The paper's parameters (daemon.core.controller.ControllerParams),
  # shown with the default preset's values; uncomment to override:
  # R_v: 0.133  # virtual wheel radius R_v; [0.01, 1] m
  # mu_r: 0.05  # scaler of the minimum incircle radius R_v/mu_r; [0.001, 10]
  # sigma: 0.38  # critical velocity ratio, v_c = v_m (1 - sigma); [0, 1]
  # T: 2.0  # speed scale of lambda_s's decay above v_c; [0.01, 100] m/s
  # lambda_t: 1.05  # divisor of lambda_s in delta = lambda_s/lambda_t; [0.5, 1000]
  # v_m: 1.666667  # maximum velocity allowance v_m; [0.1, 10] m/s
  # n: 2.0  # reliance on the controller (1 = user alone); [1, 25.5]
  # v_max_mps: 1.666667  # user-only forward speed at Forward = +1 (WHILL: 6 km/h); [0.1, 4] m/s
  # v_rev_max_mps: 0.555556  # user-only reverse speed at Forward = -1 (WHILL: 2 km/h); [0, 2] m/s
  # omega_max_radps: 1.5  # user-only yaw rate at |Side| = 1; [0.1, 3] rad/s
  # stick_deadband: 0.08  # radial stick deadband: hypot(Forward, Side) <= this is neutral (controlled stop); [0, 0.5]
  # heading_hold: true  # hold the heading the stick asks for (psi_ref integrates the user's yaw rate); off in the paper preset
  # hold_gain: 1.5  # the heading loop's gain before the paper's zeta: dpsi = hold_gain * error (1 = the error as is); [0.01, 5]
  # hold_max_error_rad: 0.35  # largest heading error heading hold corrects; the reference is dragged beyond it; [0, 1.5708] rad
  # zeta_linear_zone_rad: 0.05  # |dpsi| below this uses the chord of zeta (no infinite slope); 0 = paper exactly; [0, 0.5] rad
  # spin_blend_start_rad: 1.309  # stick angle from which the blend fades to the user alone (spin on the spot); [0.5, 1.5] rad

limits:
  max_forward_mps: 1.6667  # forward speed limit (WHILL: 6 km/h); [0, 1.6667] m/s (simulation.lift_limits: up to 3.5)
  max_reverse_mps: 0.5556  # reverse speed limit, as a magnitude (2 km/h); [0, 0.5556] m/s (simulation.lift_limits: up to 2)
  max_yaw_rate_radps: 1.5  # yaw rate limit; [0, 3.8888] rad/s (simulation.lift_limits: up to 6)
  max_linear_accel_mps2: 0.8  # acceleration limit while speeding up (|v| grows); [0.05, 2] m/s^2 (simulation.lift_limits: up to 3)
  max_linear_decel_mps2: 1.5  # deceleration limit while slowing down (|v| falls); at least stop_decel_mps2; [0.1, 2] m/s^2 (simulation.lift_limits: up to 4)
  max_angular_accel_radps2: 3.0  # angular acceleration limit, both directions; [0.1, 8] rad/s^2 (simulation.lift_limits: up to 12)
  max_linear_jerk_mps3: 5.0  # limit on the rate of change of acceleration; [0.1, 50] m/s^3
  max_angular_jerk_radps3: 20.0  # limit on the rate of change of yaw accel.; [0.5, 200] rad/s^3
  max_lateral_accel_mps2: 1.0  # bound on |v omega| (centripetal) against tipping; [0, 4] m/s^2
  max_wheel_rim_mps: 1.6667  # each wheel's rim speed |v -/+ omega l/2|; at least the forward and reverse limits; [0, 1.6667] m/s (simulation.lift_limits: up to 3.5)
  max_spin_rim_mps: 0.9722  # rotational part of the rim speed, |omega| l/2 (a turn on the spot; WHILL 3.5 km/h); [0, 0.9722] m/s
  stop_decel_mps2: 1.0  # deceleration of every controlled stop (choice 5); [0.1, 2] m/s^2 (simulation.lift_limits: up to 4)
  max_step_s: 0.1  # longer gaps between ticks count as this long (at least the slowest tick period); [0.05, 1] s

estimator:
  velocity_filter_tau_s: 0.05  # Time constant of the first-order low-pass on wheel speeds (lag = tau + half a frame). Also bounds timestamp-jitter error to 2 J |w| / tau. 0 means raw angle differences.; [0, 1] s
  max_wheel_speed_radps: 25.0  # Largest plausible wheel speed (about 2x the 12.5 rad/s top speed); an increment implying more is an implausible encoder jump.; [1, 100] rad/s
  jump_dt_floor_s: 0.01  # Smallest interval used when computing the implied wheel speed for jump detection, so frames bunched by receive-time jitter are not mistaken for jumps (nominal frame period).; [0, 0.1] s
  max_encoder_gap_s: 0.1  # Longest interval between encoder samples that is still integrated; after a longer gap the sample re-references. Capped at 0.9 pi / max_wheel_speed (unaliased wrap).; [0.015, 1] s
  max_gyro_gap_s: 0.05  # Longest interval between gyro samples that is still integrated; across a longer gap the heading is bridged with the odometry increment instead.; [0.015, 1] s
  heading_crossover_s: 20.0  # Complementary-filter crossover: the heading follows the gyro at shorter time scales and the odometry heading at longer ones. A residual gyro bias b costs at most tau * b.; [0.5, 3600] s
  standstill_wheel_radps: 0.02  # Both filtered wheel speeds at or below this count as standing still.; [0, 0.5] rad/s
  standstill_hold_s: 0.5  # How long the wheels must have been still before the chair counts as standing still (gyro bias learning and the zero-angular-rate heading update start then).; [0, 10] s
  gyro_bias_tau_s: 10.0  # Time constant of the standstill low-pass of the gyro reading into its bias (a running mean until that many seconds of standstill have been averaged).; [0.1, 3600] s
  max_gyro_bias_radps: 0.1  # A standstill gyro reading larger than this is not taken as bias (the chair is being turned by something other than its wheels, or the gyro is faulty).; [0, 1] rad/s
  initial_gyro_bias_radps: 0.0  # Gyro bias assumed before the first standstill (e.g. from a calibration run).; [-1, 1] rad/s
  gyro_max_abs_radps: 40.0  # A gyro reading beyond this magnitude is rejected as invalid (above any real sensor range); saturation below it is the service's decision.; [1, 100] rad/s

profiles:
  levels:
    - name: "slow"  # shown in status lines
      speed_scale: 0.4  # fraction of the speed limits; [0.05, 1]
      yaw_scale: 0.6  # fraction of the yaw-rate limit; [0.05, 1]
      accel_scale: 0.6  # fraction of the acceleration limits; [0.1, 1]
    - name: "normal"  # shown in status lines
      speed_scale: 1.0  # fraction of the speed limits; [0.05, 1]
      yaw_scale: 1.0  # fraction of the yaw-rate limit; [0.05, 1]
      accel_scale: 1.0  # fraction of the acceleration limits; [0.1, 1]
  active: 1  # index of the profile at start (0-based); [0, 15]
  low_battery: 0  # index of the profile forced at low battery; [0, 15]

timing:
  tick_hz: 100.0  # control tick rate; [20, 1000] Hz
  status_hz: 10.0  # AssistStatus/AssistState heartbeat rate; [1, 50] Hz
  joystick_timeout_ms: 100.0  # joystick older than this: latching stop; [20, 500] ms
  encoder_timeout_ms: 100.0  # encoders older than this: latching stop; [20, 500] ms
  imu_timeout_ms: 100.0  # IMU older than this: odometry-only heading; [20, 1000] ms
  chair_status_timeout_ms: 300.0  # ChairStatus older than this: latching stop; [100, 2000] ms
  watchdog_late_ms: 250.0  # no systemd WATCHDOG=1 ping while any tick has been later than this; [20, 5000] ms
  max_counter_gap: 3  # largest E2E counter step accepted (step-1 frames counted as lost); [1, 14]
  counter_sync_steps: 1  # after an E2E wrong sequence the next good frame becomes the reference, rejected, and frames are accepted again only once this many consecutive counter steps of 1..max_counter_gap follow it (a jumping counter gets no frame through); each step costs one frame period of recovery, and at most 4 keep the shortest such burst (max_counter_gap lost frames) under the 100 ms input timeouts at 100 Hz; [1, 4] steps

monitor:
  motor_mismatch_radps: 2.0  # measured wheel speed further than this from the command counts as not following; [0.2, 20] rad/s
  motor_mismatch_ms: 500.0  # how long a wheel may not follow before a fault; [50, 5000] ms
  yaw_mismatch_radps: 0.2  # chair yaw rate from the measured wheel speeds further than this from the yaw rate of the expected wheel speeds (command through the motor model): uncommanded yaw; [0.05, 1.5] rad/s
  motor_max_wheel_accel_radps2: 15.0  # the motors' torque limit as a wheel angular acceleration (WHILL Model C: 15, 2.0 m/s^2 at the rim): the yaw-rate check's motor model follows no faster, and the tilt compensation takes the estimated speed to change no faster; [1, 200] rad/s^2
  yaw_mismatch_ms: 50.0  # how long the yaw-rate gap must last before YAW_RATE_MISMATCH brakes the chair; [0, 500] ms
  low_battery_percent: 15.0  # battery at or below this: low-battery profile; [0, 100] %
  tilt_reduce_deg: 8.0  # tilt beyond this: reduced speed (degrading); [1, 45] deg
  tilt_stop_deg: 15.0  # tilt beyond this: latching stop; [2, 60] deg
  tilt_reduce_scale: 0.5  # speed scale applied while tilted beyond tilt_reduce_deg; [0.1, 1]
  imu_stuck_ms: 1000.0  # gyro bit-identical this long while the wheels turn: IMU stuck; [100, 10000] ms
  accel_stuck_ms: 500.0  # accelerometer bit-identical on all three axes this long while its frames keep coming, parked or moving: ACCEL_STUCK (tilt unjudged, reduced speed); [100, 10000] ms
  accel_saturation_mps2: 30.0  # |any accelerometer axis| at or above this is the sensor's full scale: ACCEL_IMPLAUSIBLE at once (set it just below the real sensor's range); [12, 32.767] m/s^2
  accel_magnitude_tolerance_mps2: 2.0  # filtered specific force, the chair's own acceleration removed, further than this from g is no gravity (a slope keeps |g|): ACCEL_IMPLAUSIBLE after accel_implausible_ms; keep it above hypot(max(limits.max_linear_accel_mps2, max_linear_decel_mps2), max_lateral_accel_mps2), the most the compensation can be off (docs/faults.md); [0.5, 9] m/s^2
  accel_implausible_ms: 500.0  # how long |filtered specific force| must stay off g before ACCEL_IMPLAUSIBLE; [0, 10000] ms
  imu_saturation_radps: 30.0  # |gyro| at or above this: saturated; [1, 32.767] rad/s
  imu_disagree_radps: 0.35  # gyro vs odometry yaw rate gap for disagreement; [0.05, 5] rad/s
  imu_disagree_ms: 500.0  # how long the gap must last; [50, 10000] ms
  fault_log_interval_s: 5.0  # a repeated fault is logged at most once per interval; [0.1, 600] s

recording:
  enabled: true  # record every received and sent frame
  directory: "/var/log/wheelassist"  # where the rotating logs go: an absolute path, not / nor in a system directory
  format: "blf"  # log file format; blf | asc | log | csv
  max_file_mb: 16.0  # rotate at this size at the most (earlier on a small budget or disk: 1/8 of either); [0.1, 4096] MiB
  max_total_mb: 256.0  # delete the oldest files past this total (files holding a stop: up to half of it); [1, 65536] MiB
  flush_interval_s: 1.0  # a power cut loses at most this much; [0.05, 10] s
  queue_frames: 20000  # frames buffered before drops are counted; [100, 1e+07]

bus:
  interface: "socketcan"  # python-can interface (socketcan, virtual, pcan, kvaser, slcan, ...)
  channel: "can0"  # interface channel (can0, vcan0; any name for virtual)
  bitrate: 500000  # bit rate, as the DBC's Baudrate (SocketCAN takes it from `ip link` instead); [10000, 1e+06] bit/s
  receive_timeout_s: 0.05  # longest single bus.recv() call of the reader thread (bounds how soon it stops); [0.001, 1] s
  send_timeout_s: 0.001  # how long a send may wait for room in the transmit queue before it counts as failed; [0, 0.005] s
  queue_frames: 1024  # received frames buffered for the control loop; past it the oldest are dropped; [16, 1e+06]
  error_backoff_s: 0.1  # pause after a receive error before trying again; [0.001, 10] s
  stall_timeout_s: 0.5  # a bus.recv() call overdue by this much is reported as a stalled reader; [0.01, 10] s
  kernel_filters: true  # install receive filters for the identifiers the receiver accepts

# Only the offline tools (sim, evaluate, replay; check-config --simulation) accept
# this section; run and check-config refuse it:
# simulation:
#   lift_limits: false  # the envelope's limits may go past the chair's maxima up to their simulation ceilings (daemon.core.safety.Limits sim_hi: 3.5 m/s forward and at the rim), as the evaluation does to drive the paper's v_m
