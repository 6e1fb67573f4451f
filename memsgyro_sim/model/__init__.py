"""Device description and the 6-DOF equations of motion; pure numpy/scipy, no ROS."""
