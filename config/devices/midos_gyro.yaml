# MIDOS vibratory gyroscope: a proof mass on two long beams above a chip (seed paper, Fig. 4).
# Units: SI throughout (m, kg, Pa, V, K, Hz).
name: midos_gyro
description: >
  Square proof mass suspended between two long beams along x, driven out of plane (z) by an
  electrode on the chip underneath, sensing in plane (y); rate input along the beams (x).
  Side electrodes on the y faces carry a DC bias that tunes the sense mode.
sources: >
  Measured natural frequencies (seed paper, Table 2): z 1.992 kHz, y 3.224 kHz. The
  Degani 1998 J. MEMS 7(3) dimensions were not found (physics.md section 2), so the geometry
  is ours: the proof-mass size and thickness and the beam thickness are assumed; the beam
  width is fitted to w = t f_y / f_z (k_y / k_z = (w / t)^2 for guided beams), and the beam
  length to f_z = 1.992 kHz with the rigid-mass closed form f = sqrt(2 E w t^3 / (L^3 m)) / 2 pi.
  Silicon: E = 169 GPa (<110> direction) and nu = 0.22 as an isotropic approximation
  (Hopcroft, Nix & Kenny, J. MEMS 19(2):229, 2010). Gaps, electrode sizes and the 10 mTorr
  package pressure (the pressure of the paper's resonator test) are assumed.
environment:
  temperature: 300.0
  pressure: 1.333          # 10 mTorr
materials:
  silicon: {youngs_modulus: 169.0e+9, poisson_ratio: 0.22, density: 2330.0}
body:
  outline:
    rectangle: {x: [-600.0e-6, 600.0e-6], y: [-600.0e-6, 600.0e-6]}
  thickness: 20.0e-6
  density: 2330.0
beams:
  - name: beam_left
    frame_point: [-2630.0e-6, 0.0, 10.0e-6]
    body_point: [-600.0e-6, 0.0, 10.0e-6]
    width: 32.4e-6
    thickness: 20.0e-6
    material: silicon
  - name: beam_right
    frame_point: [2630.0e-6, 0.0, 10.0e-6]
    body_point: [600.0e-6, 0.0, 10.0e-6]
    width: 32.4e-6
    thickness: 20.0e-6
    material: silicon
squeeze_films:
  - name: film_under_mass
    face: bottom
    extent: {x: [-600.0e-6, 600.0e-6], y: [-600.0e-6, 600.0e-6]}
    gap: 10.0e-6
electrodes:
  - name: drive_bottom
    face: bottom
    extent: {x: [-500.0e-6, 500.0e-6], y: [-500.0e-6, 500.0e-6]}
    gap: 10.0e-6
    source: drive
  - name: sense_bias_ypos
    face: y+
    extent: {x: [-500.0e-6, 500.0e-6], z: [0.0, 20.0e-6]}
    gap: 3.0e-6
    source: sense_bias
    quadrature: 4
  - name: sense_bias_yneg
    face: y-
    extent: {x: [-500.0e-6, 500.0e-6], z: [0.0, 20.0e-6]}
    gap: 3.0e-6
    source: sense_bias
    quadrature: 4
gyro:
  # Rate input along the beams (x); drive out of plane (z), Coriolis sense in plane (y).
  # The electronics (set-points, loop bandwidths, pick-off noise) are assumed, not from the paper.
  rate_axis: x
  drive:
    mode: closed_loop
    source: drive
    dof: z
    dc_bias: 5.0               # V
    amplitude_setpoint: 1.0e-6 # m, a tenth of the 10 um gap
    supply_limit: 5.0          # V: the AC amplitude the AGC may apply (peak 10 V < static pull-in 18.7 V)
    pll_bandwidth: 20.0        # Hz
    agc_bandwidth: 10.0        # Hz
  sense:
    dof: y
    bias_source: sense_bias
    dc_bias: 0.0               # V (the side electrodes tune the sense mode down; see `memsgyro modes --voltage sense_bias=V`)
    pickoff:
      kind: optical            # the MIDOS readout of the seed paper
      displacement_noise: 1.0e-13   # m/sqrt(Hz), assumed shot-noise floor
    bandwidth: 100.0           # Hz
    output_rate: 1000.0        # Hz
