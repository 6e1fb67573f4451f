"""Time integration, drive and sense electronics and noise; pure numpy/scipy, no ROS."""
