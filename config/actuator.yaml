# The actuator: the model of Kelkar et al., Eng. Proc. 2023, 59, 202 (Tables 1 and 2), in SI units.
# One file, two readers: `pfh-sim --params` and actuator_node (`--ros-args --params-file`)
# read the same keys under `model`; actuator_node's own settings come first. The loaders refuse
# unknown, missing, mistyped, non-finite or out-of-range values with a message naming the key.
/**:
  ros__parameters:
    # actuator_node: the drive around the model (pfh_ros/device.py; its schema: device_settings.py)
    rate_hz: 1000.0                 # Hz        loop and publishing rate; the model step is 1/rate_hz
    realtime_priority: 50           #           SCHED_FIFO priority of the loop thread if granted; 0 = normal
    v_min: 0.0                      # V         commands below are clamped
    v_max: 150.0                    # V         commands above are clamped (the paper's 0 ... 150 V)
    slew_rate_limit: 0.0            # V/s       0 = no limit
    command_timeout: 0.0            # s         watchdog; 0 = off
    timeout_action: hold            #           hold (the last command) or zero (drive to 0 V)
    hold: zoh                       #           zoh, or foh (ramps over one step)
    joint_prefix: ""                #           prepended to the joint names psa, apa, pha
    hardware_id: pfh_actuator_sim   #           hardware_id of the diagnostics status
    noise_psa: 0.0                  # m         standard deviation of the position noise, per stage
    noise_apa: 0.0                  # m
    noise_pha: 0.0                  # m
    noise_seed: 0                   #           the same seed gives the same noise
    autostart: true                 #           configure and activate at start; false: unconfigured, for ros2 lifecycle set
    clock:                          #           the node as the clock (docs/simtime.md)
      publish: false                #           true: publish /clock from the simulated time (not with use_sim_time)
      real_time_factor: 1.0         #           1 = real time, N = N times faster, 0 = as fast as it can
      period: 0.0                   # s         /clock every this much simulated time; 0 = every sample
      start_time: 1.0               # s         simulated instant of the first sample (> 0)
      start_paused: false           #           hold at start_time, no sample yet, until ~/pause false, ~/step or ~/run_to
      start_subscribers: 0          #           start once /clock and the sample topics have this many matched subscriptions in all
      followers: [""]               #           Clock topics of nodes the clock must not outrun (a recorder's ~/recorded_until); [""] = none
      max_lead: 0.1                 # s         how far the clock may run ahead of its slowest follower
      step_count: 1                 #           samples per ~/step
      run_until: 0.0                # s         the instant ~/run_to runs to
    lockstep:
      enabled: false                #           wait for the controller's answer after every sample (with clock.publish)
      topics: [""]                  #           the answering command topics; [""] = any of them
      answer_every: 1               #           samples per answer (a controller on a timer)
      timeout: 1.0                  # s         wall time without an answer before the controller counts as lost
    servo:
      # Servo mode (pfh_ros/servo/settings.py, ServoSettings): a position loop on one stage. The gains act
      # in metres of that stage (the output goes through the inverse model to volts), so they
      # hold for every stage. Designed by pfh-tune on this file (the paper's model) at 1 kHz:
      # pfh-tune config/actuator.yaml; actuator_realistic.yaml carries its own (docs/servo.md).
      enabled: false                #           off: voltage_cmd drives the stage (open loop)
      stage: pha                    #           psa, apa or pha
      kp: 0.0168                    #           m asked per m of error
      ki: 701.9                     # 1/s
      kd: 1.644e-7                  # s         on the measurement
      derivative_filter: 1.0e-3     # s         first-order filter of the derivative
      anti_windup: reach            #           reach (conditional, and holds the reach the drive found), conditional, or none
      feedforward: hysteresis       #           none, static (inverse static gain), hysteresis (and inverse hysteresis)
      inverse_dynamics: true        #           the feed-forward also inverts the lowest mode
      max_velocity: 0.0             # m/s       motion profile toward position_cmd; 0 = none
      max_acceleration: 0.0         # m/s^2     0 = none (both 0: a step)
      friction: none                #           none, or coulomb (the seal's friction fed forward)
      friction_velocity_band: 1.0e-3    # m/s   tanh(v/band): the smooth sign
      friction_adaptation: 30.0     # 1/s       learns a friction unlike the configured one
      friction_error_gain: 10.0     # 1/s       the error's share of the sign: pushes a stuck stage on
      mode_filter_damping: 0.0      #           0: no filter at the lowest mode
      # joint_trajectory's acceptance, with joint_trajectory_controller's names and defaults
      allow_nonzero_velocity_at_trajectory_end: false   # false: a last point that moves is refused
      interpolate_from_desired_state: false             # false: start from the measured state
      max_trajectory_points: 10000  #           longer trajectories are refused unread
    model:
      # Piezo stack actuator (PSA), Table 2
      psa_mass: 3.8e-3              # kg        m_p, the bond graph's I element
      psa_stiffness: 50.0e+6        # N/m       k_p = 50 N/um, the C element is 1/k_p
      psa_damping: 150.0            # N*s/m     c_p, the R element
      psa_capacitance: 1.55e-6      # F         C (not used by the paper's model)
      d33: 0.1334e-6                # m/V       electromechanical coupling
      # Flexural amplifier (APA), Table 2
      flexure_stiffness: 28.903e+6  # N/m       k_s = 28.903 N/um
      flexure_gain: 6.39            #           AF_f
      # Hydraulic piston amplifier (PHA), Tables 1 and 2. The gain may be given here, or
      # left out to be derived as (d_1/d_2)^2; given, it must agree with the diameters
      # to 0.1 % (79.02 is the table's rounding of 79.012).
      hydraulic_gain: 79.02         #           AF_h
      input_piston_diameter: 40.0e-3    # m     d_1
      output_piston_diameter: 4.5e-3    # m     d_2
      chamber_diameter: 41.0e-3     # m         D_c
      chamber_depth: 4.0e-3         # m         h_c
      # false: the bond graph of Fig. 1a as the paper simulated it (reproduces Table 3).
      # true: Section 2.2.2's reading, the flexure stiffness k_s loads the stack (k_p + k_s).
      flexure_loading: false
      # ---- Beyond the paper: the non-ideal actuator (pfh_ros.model.nonideal). Every effect is
      # off here (zero, or none), so Table 3 is unchanged; config/actuator_realistic.yaml, an
      # overlay on this file, turns them on with the source of each value. The shape keys below
      # an off switch are not used here; the overlay uses them as they are.
      hysteresis_model: none        #           none, bouc_wen or prandtl_ishlinskii
      hysteresis_reference_pp: 150.0    # V     free stroke kept at d33*Vpp for this pp drive
      bouc_wen_alpha: 0.3           #           dh/dV = alpha - beta*sgn(dV)*h - gamma*|h|; fitted
                                    #           to PI's 10-15 % loop width at 150 Vpp
      bouc_wen_beta: 0.01           # 1/V       beta = gamma: the common symmetric choice
      bouc_wen_gamma: 0.01          # 1/V
      pi_operator_count: 10         #           play operators, thresholds evenly spaced
      pi_threshold_max: 60.0        # V
      pi_hysteretic_fraction: 0.35  #           weight of the play operators
      creep_per_decade: 0.0         #           gamma_c (0: off)
      creep_start_time: 0.1         # s         nominal displacement 0.1 s after a step
      creep_end_time: 3600.0        # s         one lag per decade up to here
      output_piston_mass: 0.0       # kg        0: the paper's massless stages
      load_mass: 0.0                # kg
      load_stiffness: 0.0           # N/m
      load_force: 0.0               # N         + along the stroke
      fluid_bulk_modulus: 0.0       # Pa        0: rigid fluid
      entrained_air_fraction: 0.0   #           volume fraction
      air_pressure: 101325.0        # Pa        absolute, for the air's bulk modulus
      seal_coulomb_friction: 0.0    # N         0: off
      seal_viscous_friction: 0.0    # N*s/m
      leakage_clearance: 0.0        # m         0: sealed
      leakage_length: 5.0e-3        # m         the output piston's guided length
      oil_viscosity: 0.03           # Pa*s      ISO VG 32 at 40 C: 32 mm^2/s * 870 kg/m^3 = 0.028
      drive_resistance: 0.0         # ohm       0: ideal voltage source
      drive_current_limit: 0.0      # A         0: unlimited
