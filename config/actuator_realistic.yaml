# The realistic actuator: an overlay on actuator.yaml that turns on every non-ideal effect of
# pfh_ros.model.nonideal. It holds only the keys it changes; Tables 1 and 2 and the shape keys
# it shares with actuator.yaml (Bouc-Wen alpha, beta, gamma, creep times, oil, leakage length)
# come from there. Lay it over actuator.yaml as ROS does with several parameter files:
#   actuator_node --ros-args --params-file actuator.yaml --params-file actuator_realistic.yaml
#   pfh-sim --params actuator_realistic.yaml           (pfh-sim starts from actuator.yaml)
# Each value names its source: a datasheet figure, a textbook formula or a published range
# (docs/nonideal.md has the figures they give).
/**:
  ros__parameters:
    model:
      # Hysteresis, Bouc-Wen (n = 1) on the stack voltage: PI (Physik Instrumente) give 10-15 %
      # of the stroke at full drive and ~2 % at small signal; actuator.yaml's alpha, beta and
      # gamma give 11 % at 150 Vpp and 3.3 % at 30 Vpp (pfh-sim --loop).
      hysteresis_model: bouc_wen
      # Creep: PI give 1-2 % of the step per decade of time; the middle of that range.
      creep_per_decade: 0.015       #           dL(t) = dL(0.1 s)*(1 + 0.015*log10(t/0.1 s))
      # Output side: a steel piston of the output diameter, 16 mm long:
      # 7850 kg/m^3 * pi/4 * (4.5 mm)^2 * 16 mm = 2.0 g (the 18 kHz stack mode becomes ~50 Hz).
      output_piston_mass: 2.0e-3    # kg
      # Fluid: mineral oil, beta = 1.5 GPa (hydraulics textbooks give 1.4-1.7 GPa, e.g.
      # Merritt, Hydraulic Control Systems, 1967, ch. 2), with 0.2 % entrained air at 1 atm:
      # 1/beta_e = (1 - a)/beta + a/p gives 49 MPa (tens of MPa, as with air in the oil).
      fluid_bulk_modulus: 1.5e+9    # Pa
      entrained_air_fraction: 0.002 #           a
      # Seal friction at the output piston: 0.2 N Coulomb, a typical O-ring seal at this size
      # (about 1.3 mm of the stroke with flexure loading, 2.0 mm without); viscous: Couette
      # shear in the gap, c = eta*pi*d_2*l/h = 0.03*pi*4.5 mm*5 mm/5 um = 0.42 N*s/m.
      seal_coulomb_friction: 0.2    # N
      seal_viscous_friction: 0.42   # N*s/m
      # Laminar leakage past the output piston, Q = pi*d_2*h^3*dp/(12*eta*l) (plane Poiseuille
      # flow in an annulus): G = 9.8e-16 m^3/(s*Pa); a held position under load drifts with
      # tau = (A_2^2/k + V_0/beta_e)/G, 24 min against the stack's own output stiffness (196 N/m).
      leakage_clearance: 5.0e-6     # m         radial, an H7/g6-class sliding fit of a 4.5 mm piston
      # Drive electronics: the stack's 1.55 uF (Table 2) on an amplifier with a 100 mA current
      # limit (slew I/C = 64.5 V/ms) and 10 ohm output resistance (RC corner
      # 1/(2*pi*R*C) = 10.3 kHz, below the 18 kHz stack mode).
      drive_resistance: 10.0        # ohm
      drive_current_limit: 0.1      # A
    servo:
      # The servo designed for this actuator by pfh-tune (pfh-tune config/actuator_realistic.yaml,
      # docs/servo.md): phase margin 45.1 deg at 74.8 Hz, gain margin 11.1 dB, |S| <= 1.87 at 1 kHz.
      kp: 0.1302                    #           m asked per m of error
      ki: 540.1                     # 1/s
      kd: 5.739e-3                  # s         on the measurement: damps the 48 Hz load mode
      derivative_filter: 1.0e-3     # s
      max_velocity: 0.217           # m/s       the profile at which the inverse dynamics asks 5 %
      max_acceleration: 45.7        # m/s^2     of the stroke at the load mode
      friction: coulomb             #           the seal's 0.2 N fed forward (1.1 mm each way)
      friction_velocity_band: 1.0e-3    # m/s
      friction_adaptation: 30.0     # 1/s
      friction_error_gain: 10.0     # 1/s
      mode_filter_damping: 0.0      #           no mode filter: worse under a friction unlike this one
