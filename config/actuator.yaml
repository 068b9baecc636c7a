# The actuator: the model of Kelkar et al., Eng. Proc. 2023, 59, 202 (Tables 1 and 2), in SI units.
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
