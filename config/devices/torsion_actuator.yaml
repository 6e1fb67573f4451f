# Electrostatic torsion actuator for the pull-in study (seed paper Table 1; Degani et al. 1998).
# Units: SI throughout.
name: torsion_actuator
description: >
  A rigid plate on two short torsion bars along x, over two electrodes on the chip: `outer`
  runs from the torsion axis to the plate edge (beta = a1/a2 = 0), `half` from half the
  half-width to the edge on the other side (beta = 0.5).
sources: >
  The Degani 1998 dimensions were not found (physics.md section 1), so the geometry is ours,
  dimensioned so that the analytic 1-DOF pull-in of the `outer` electrode is 3.1 mrad and
  48 V (the seed paper's "calculation" row of Table 1): with a2 = 500 um and beta = 0,
  phi_PI = 0.440423 gives the gap d = theta_PI a2 / phi_PI = 3.51934 um, and
  k_theta = eps0 w V^2 g(phi_PI, 0) / (2 theta^3) = 1.41399e-5 N m/rad for w = 200 um;
  the torsion-bar length 41.736 um is fitted to k_theta = 2 G J / L (Roark J, 8 x 30 um
  bars). The bars are tall so that the vertical stiffness (about 1e6 N/m) keeps the plate's
  sag at pull-in below 1e-4 of the gap, as the 1-DOF analysis assumes. The plate works in
  vacuum with no gas film; the `settling` bushing is a fitted viscous damper (damping ratio
  about 0.3 on each rigid-body mode, zero stiffness) so time runs reach steady state.
environment:
  temperature: 300.0
  pressure: 1.333
materials:
  silicon: {youngs_modulus: 169.0e+9, poisson_ratio: 0.22, density: 2330.0}
body:
  outline:
    rectangle: {x: [-100.0e-6, 100.0e-6], y: [-500.0e-6, 500.0e-6]}
  thickness: 30.0e-6
  density: 2330.0
beams:
  - name: bar_left
    frame_point: [-141.736e-6, 0.0, 15.0e-6]
    body_point: [-100.0e-6, 0.0, 15.0e-6]
    width: 8.0e-6
    thickness: 30.0e-6
    material: silicon
  - name: bar_right
    frame_point: [141.736e-6, 0.0, 15.0e-6]
    body_point: [100.0e-6, 0.0, 15.0e-6]
    width: 8.0e-6
    thickness: 30.0e-6
    material: silicon
electrodes:
  - name: outer
    face: bottom
    extent: {x: [-100.0e-6, 100.0e-6], y: [0.0, 500.0e-6]}
    gap: 3.51934e-6
    source: v_outer
    quadrature: 16
  - name: half
    face: bottom
    extent: {x: [-100.0e-6, 100.0e-6], y: [-500.0e-6, -250.0e-6]}
    gap: 3.51934e-6
    source: v_half
    quadrature: 16
bushings:
  - name: settling
    point: [0.0, 0.0, 15.0e-6]
    stiffness:
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
    damping:
      - [9.89e-2, 0, 0, 0, 0, 0]
      - [0, 1.90e-2, 0, 0, 0, 0]
      - [0, 0, 7.11e-2, 0, 0, 0]
      - [0, 0, 0, 7.70e-11, 0, 0]
      - [0, 0, 0, 0, 5.04e-10, 0]
      - [0, 0, 0, 0, 0, 6.78e-10]
