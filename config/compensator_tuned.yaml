# compensator tuned by `dmpc-pitch tune --out config --json out/tune/tuning.json --report docs/tuning_report.md --popsize 8 --maxiter 30 --compare config/dmpc_tuned_no_estimator.yaml` (docs/tuning.md).
# Meets the requirements over 1005 runs of the uncertainty set: 1005 settled, worst 2 % settling 11.7 s, overshoot 0 %, min gain margin 2.96, phase 30.4 deg, delay 0.0825 s.
# Use: dmpc-pitch run --config <this>; ros2 run dmpc_pitch <node> --ros-args --params-file <this>
/**:
  ros__parameters:
    rate_hz: 100.0
    physics_rate_hz: 400.0
    queue_depth: 100
    executor: events
plant:
  ros__parameters:
    body: linear
    duration_s: 0.0
    wait_subscribers: 0
    wait_timeout_s: 10.0
    wait_fins_s: 10.0
    clock_every_step: false
    progress_s: 1.0
    coast_s: 0.0
    ne: 2.8284271247461903
    l_m: 3.386
    m_kg: 260.0
    S_m2: 0.12566
    Iy_kg_m2: 253.1
    CLalpha_nominal: 23.5
    CLdelta_nominal: 3.0197
    lc_m: -0.8285
    lcp_m: -0.0921
    u_m_s: 75.0
    rho_kg_m3: 1.225
    CD: 0.3
    g_m_s2: 9.80665
    CLalpha_factor: 1.0
    CLdelta_factor: 1.0
    b1_reading: CLdelta
    a1_sign: printed
    nonlinear.gravity: false
    nonlinear.thrust: trim
    nonlinear.alpha_q_sign: '+'
    nonlinear.max_substep_s: 0.001
    profile.enabled: false
    profile.time_s:
    - 0.0
    - 6.0
    - 30.0
    - 50.0
    - 70.0
    - 100.0
    profile.airspeed_m_s:
    - 45.0
    - 150.0
    - 105.0
    - 70.0
    - 62.0
    - 68.0
    profile.altitude_m:
    - 50.0
    - 600.0
    - 2500.0
    - 3400.0
    - 3000.0
    - 1000.0
actuator:
  ros__parameters:
    omega_rad_s: 87.96459430051421
    zeta: 0.5
    tau_lead_s: 0.007957747154594767
    tau_lag_s: 0.06366197723675814
    limit_rad: 0.05
    delay_s: 0.015
sensor:
  ros__parameters:
    omega_rad_s: 169.64600329384882
    zeta: 0.5
    tau_s: 0.0085
    rate_noise_density: 0.0
    rate_bias_rad_s: 0.0
    pitch_noise_rad: 0.0
    noise_seed: 1
    imu_rate_hz: 100.0
    frame_id: imu_link
    angular_velocity_variance: 3.0e-06
    orientation_variance: 1.0e-06
compensator:
  ros__parameters:
    limit_rad: 0.05
    Kp: -0.746457
    Kr: -0.334127
    omega_f_rad_s: 220.378
    zeta_f: 0.481869
    discretization: tustin
    telemetry.pitch_axis: -y
    telemetry.pitch_source: imu
    telemetry.initial_pitch_rad: 0.0
    telemetry.expected_frame_id: ''
    telemetry.max_rate_rad_s: 10.0
    telemetry.max_pitch_rad: 1.5
    telemetry.quaternion_norm_tol: 0.01
    telemetry.max_stamp_jump_s: 0.1
    telemetry.max_stamp_age_s: 0.0
    telemetry.stamp_resync_count: 5
    telemetry.min_rate_hz: 60.0
    telemetry.max_clock_offset_s: 1.0
    telemetry.pitch_topic_timeout_s: 0.1
    safety.ref_min_rad: -0.5
    safety.ref_max_rad: 0.5
    safety.ref_rate_max_rad_s: 20.0
    safety.watchdog_periods: 10
    safety.startup_timeout_s: 1.0
    safety.takeover_wait_s: 0.5
    safety.safe_command_rad: 0.0
    safety.recovery_slew_rad_s: 0.5
    safety.saturation_warn_s: 5.0
    safety.diagnostics_period_s: 1.0
    schedule.enabled: false
    schedule.method: table
    schedule.airspeed_min_m_s: 30.0
    schedule.airspeed_max_m_s: 250.0
    schedule.density_min_kg_m3: 0.3
    schedule.density_max_kg_m3: 1.4
    schedule.airspeed_points: 25
    schedule.density_points: 13
    schedule.stale_s: 0.1
    schedule.fallback_s: 1.0
    schedule.max_log_rate_per_s: 2.0
    schedule.reference_airspeed_m_s: 75.0
    schedule.reference_density_kg_m3: 1.225
    schedule.scale_min: 0.2
    schedule.scale_max: 5.0
reference:
  ros__parameters:
    kind: step
    amplitude_rad: 0.1
    start_s: 0.0
    period_s: 20.0
    duration_s: 50.0
    start_on: imu
    start_timeout_s: 10.0
