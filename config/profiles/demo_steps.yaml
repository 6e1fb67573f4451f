# Rate-table profile for `make demo` (rate_table -p profile:=file -p interpolation:=previous):
# rows [t, wx, wy, wz] in s and rad/s, sensor frame; each rate is held until the next row.
# midos_gyro senses about x: 0.3 s at rest while the drive locks, three 0.5 s steps for the
# scale factor, then at rest for the Allan deviation until the end of the run (`make demo`
# runs 16 s: 14 s at rest identify the angle random walk; bias instability needs hours).
points:
  - [0.0, 0.0, 0.0, 0.0]
  - [0.3, 1.0, 0.0, 0.0]
  - [0.8, 2.0, 0.0, 0.0]
  - [1.3, -1.0, 0.0, 0.0]
  - [1.8, 0.0, 0.0, 0.0]
