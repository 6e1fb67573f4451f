# H-shaped torsion microresonator of the seed paper's decay experiment (section 3.1, Fig. 2-3).
# Units: SI throughout.
name: torsion_resonator
description: >
  An H-shaped plate (two bars joined by a cross bar) on two long torsion beams along x,
  above a chip with an electrode under one side; a 20 Hz, 45 % duty square wave on that
  electrode kicks the plate at every edge and the tilt rings down at 1750 Hz.
sources: >
  Measured (seed paper 3.1): torsion mode 1750 Hz; the amplitude decays by 97 % within 14
  cycles at 10 mTorr, i.e. damping ratio zeta = 0.03983 (ln(1/0.03) = 2 pi 14 zeta /
  sqrt(1 - zeta^2)). The device's dimensions were not published, so the H outline,
  thickness, gap and beam length are assumed; the beam width (3.8461 um) is fitted to the
  1750 Hz ringing, the torsion mode's damped frequency (k = 2 G J / L with Roark's J). At
  10 mTorr the rarefied squeeze film under the bars gives a damping ratio of only about
  2e-5 (Veijola's mu_eff, physics.md section 3), far below what was measured, so the
  measured decay cannot come from the gas:
  the `measured_loss` bushing is a viscous torsional damper fitted to the measured decay
  (zeta = 0.03983 with the film's share subtracted). Its source is not modelled.
environment:
  temperature: 300.0
  pressure: 1.333
materials:
  silicon: {youngs_modulus: 169.0e+9, poisson_ratio: 0.22, density: 2330.0}
body:
  outline:
    polygon:
      - [-350.0e-6, -400.0e-6]
      - [-150.0e-6, -400.0e-6]
      - [-150.0e-6, -50.0e-6]
      - [150.0e-6, -50.0e-6]
      - [150.0e-6, -400.0e-6]
      - [350.0e-6, -400.0e-6]
      - [350.0e-6, 400.0e-6]
      - [150.0e-6, 400.0e-6]
      - [150.0e-6, 50.0e-6]
      - [-150.0e-6, 50.0e-6]
      - [-150.0e-6, 400.0e-6]
      - [-350.0e-6, 400.0e-6]
  thickness: 30.0e-6
  density: 2330.0
beams:
  - name: beam_left
    frame_point: [-850.0e-6, 0.0, 15.0e-6]
    body_point: [-350.0e-6, 0.0, 15.0e-6]
    width: 3.8461e-6
    thickness: 30.0e-6
    material: silicon
  - name: beam_right
    frame_point: [850.0e-6, 0.0, 15.0e-6]
    body_point: [350.0e-6, 0.0, 15.0e-6]
    width: 3.8461e-6
    thickness: 30.0e-6
    material: silicon
squeeze_films:
  - name: film_bar_left
    face: bottom
    extent: {x: [-350.0e-6, -150.0e-6], y: [-400.0e-6, 400.0e-6]}
    gap: 10.0e-6
  - name: film_bar_right
    face: bottom
    extent: {x: [150.0e-6, 350.0e-6], y: [-400.0e-6, 400.0e-6]}
    gap: 10.0e-6
electrodes:
  - name: kick
    face: bottom
    extent: {x: [150.0e-6, 350.0e-6], y: [50.0e-6, 400.0e-6]}
    gap: 10.0e-6
    source: kick
bushings:
  - name: measured_loss
    point: [0.0, 0.0, 15.0e-6]
    stiffness:
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
    damping:
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 1.0484e-12, 0, 0]
      - [0, 0, 0, 0, 0, 0]
      - [0, 0, 0, 0, 0, 0]
