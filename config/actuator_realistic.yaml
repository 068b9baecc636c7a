# The realistic actuator: the paper's model (Kelkar et al., Eng. Proc. 2023, 59, 202, Tables 1 and 2)
# with every non-ideal effect of pfh_ros.nonideal on. Each value names its source: a datasheet
# figure, a textbook formula, or the figure of ../shared/reference/model.md §6 it comes from.
# One file, two readers: `pfh-sim --params` and actuator_node (`--ros-args --params-file`)
# read the same keys under `model`. The loader refuses unknown, missing, mistyped,
# non-finite or out-of-range values with a message naming the key.
/**:
  ros__parameters:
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
      # ---- The non-ideal effects, each with its source.
      # Hysteresis, Bouc-Wen (n = 1) on the stack voltage: PI (Physik Instrumente) give 10-15 %
      # of the stroke at full drive and ~2 % at small signal; these values give 11 % at
      # 150 Vpp and 3.6 % at 30 Vpp (pfh-sim --loop), the free stroke kept at d33*150 V.
      hysteresis_model: bouc_wen
      hysteresis_reference_pp: 150.0    # V     the paper's full drive (Fig. 2)
      bouc_wen_alpha: 0.3           #           fitted to PI's 10-15 % at 150 Vpp (above)
      bouc_wen_beta: 0.01           # 1/V       beta = gamma: the common symmetric choice
      bouc_wen_gamma: 0.01          # 1/V
      pi_operator_count: 10         #           (used with prandtl_ishlinskii: 10.6 % at 150 Vpp)
      pi_threshold_max: 60.0        # V
      pi_hysteretic_fraction: 0.35  #
      # Creep: PI give 1-2 % of the step per decade of time; the middle of that range.
      creep_per_decade: 0.015       #           dL(t) = dL(0.1 s)*(1 + 0.015*log10(t/0.1 s))
      creep_start_time: 0.1         # s         the reference time of PI's creep formula
      creep_end_time: 3600.0        # s         an hour: one lag per decade, 5 lags
      # Output side: a steel piston of the output diameter, 16 mm long:
      # 7850 kg/m^3 * pi/4 * (4.5 mm)^2 * 16 mm = 2.0 g (model.md §6: 18 kHz -> ~50 Hz).
      output_piston_mass: 2.0e-3    # kg
      load_mass: 0.0                # kg        the bare actuator: set these for your load
      load_stiffness: 0.0           # N/m
      load_force: 0.0               # N
      # Fluid: mineral oil, beta = 1.5 GPa (hydraulics textbooks give 1.4-1.7 GPa, e.g.
      # Merritt, Hydraulic Control Systems, 1967, ch. 2), with 0.2 % entrained air at 1 atm:
      # 1/beta_e = (1 - a)/beta + a/p gives 49 MPa ("tens of MPa", model.md §6).
      fluid_bulk_modulus: 1.5e+9    # Pa
      entrained_air_fraction: 0.002 #           a
      air_pressure: 101325.0        # Pa        1 atm; isothermal air: its bulk modulus is p
      # Seal friction at the output piston: model.md §6's 0.2 N Coulomb (about 1.3 mm of the
      # stroke with flexure loading, 2.0 mm without); viscous: Couette shear in the gap,
      # c = eta*pi*d_2*l/h = 0.03*pi*4.5 mm*5 mm/5 um = 0.42 N*s/m.
      seal_coulomb_friction: 0.2    # N
      seal_viscous_friction: 0.42   # N*s/m
      # Laminar leakage past the output piston, Q = pi*d_2*h^3*dp/(12*eta*l) (plane Poiseuille
      # flow in an annulus): G = 9.8e-16 m^3/(s*Pa); a held position under load drifts with
      # tau = (A_2^2/k + V_0/beta_e)/G, 24 min against the stack's own output stiffness (196 N/m).
      leakage_clearance: 5.0e-6     # m         radial, an H7/g6-class sliding fit of a 4.5 mm piston
      leakage_length: 5.0e-3        # m         the piston's guided length
      oil_viscosity: 0.03           # Pa*s      ISO VG 32 at 40 C: 32 mm^2/s * 870 kg/m^3 = 0.028
      # Drive electronics: the stack's 1.55 uF (Table 2) on an amplifier with a 100 mA current
      # limit (model.md §6: slew I/C = 64.5 V/ms) and 10 ohm output resistance (RC corner
      # 1/(2*pi*R*C) = 10.3 kHz, below the 18 kHz stack mode).
      drive_resistance: 10.0        # ohm
      drive_current_limit: 0.1      # A
