# Rate-table profile for `make demo` (rate_table -p profile:=file -p interpolation:=previous):
# rows [t, wx, wy, wz] in s and rad/s, sensor frame; each rate is held until the next row.
# midos_gyro senses about x: 0.4 s at rest while the drive locks, then steps of +-1 and 2 rad/s.
points:
  - [0.0, 0.0, 0.0, 0.0]
  - [0.4, 1.0, 0.0, 0.0]
  - [1.0, 2.0, 0.0, 0.0]
  - [1.6, -1.0, 0.0, 0.0]
  - [2.2, 0.0, 0.0, 0.0]
