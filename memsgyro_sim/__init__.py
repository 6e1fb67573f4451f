"""memsgyro_sim: a physics-based virtual MEMS vibratory gyroscope (6-DOF rigid body on beams)."""

__version__ = '0.1.0'
