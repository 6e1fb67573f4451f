"""gyro_node and rate_table as separate processes, found through the ament index like ros2 run.

The package is built with colcon into a temporary workspace (the ``colcon_install``
fixture); ``lib/memsgyro_sim/gyro_node`` and ``lib/memsgyro_sim/rate_table`` are located
with the ``ros2 run`` lookup rules (tests/ros2_run.py) and started with the environment of
``install/setup.sh``.  The gyro runs in ``fast`` mode (the time source, /clock) and waits for
its first command; the rate table follows that /clock (``use_sim_time``) with a two-step
profile about x, midos_gyro's sensitive axis.  This test process subscribes to the gyro's
``imu/data_raw`` and ``truth/angular_velocity`` and checks that the measured rate follows
the commanded one after settling.

Tolerance per plateau: 1 % of the commanded rate, the scale-factor accuracy required of the
signal chain (issue 3, tests/test_gyro_signal_chain.py), plus 4 standard errors of the mean
of band-limited white noise, sqrt(var / (2 ENBW T)) over a window of T seconds, with var
the published noise variance and ENBW = 1.0262 x bandwidth for the 4th-order Butterworth
sense filter (Motchenbacher & Connelly 1993).
"""

import math
import signal
import subprocess
import time

from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from ros2_run import find_executable, ros2_run
from ros_helpers import DEEP, ros_context
from sensor_msgs.msg import Imu

RATES = (3.0, -5.0)           # rad/s about x, within midos_gyro's 10 rad/s full scale
DWELL = 0.45                  # s of sim time per step
DURATION = 2 * DWELL          # s of sim time the gyro runs, then exits
LOCK = 0.15                   # s: PLL + AGC lock from rest (docs/noise.md)
SETTLE = 0.05                 # s after the applied rate reaches the command: >> the 1 ms
#                               frame filter and the ~20 ms sense-filter step response
BANDWIDTH = 100.0             # Hz, gyro.sense.bandwidth of midos_gyro
ENBW = 1.0262 * BANDWIDTH     # Hz, 4th-order Butterworth
SCALE_FACTOR_TOLERANCE = 0.01


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _output(proc):
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out.decode(errors='replace')[-3000:]


def test_imu_follows_the_rate_table_after_settling(colcon_install):
    env = colcon_install.env
    for name in ('gyro_node', 'rate_table'):
        exe = find_executable('memsgyro_sim', name, env)
        assert exe.startswith(str(colcon_install.install)), exe
    with ros_context() as ctx:
        probe = rclpy.create_node('cross_process_probe', context=ctx)
        imu, truth = [], []
        probe.create_subscription(Imu, 'imu/data_raw', imu.append, DEEP)
        probe.create_subscription(Vector3Stamped, 'truth/angular_velocity', truth.append, DEEP)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(probe)
        gyro = ros2_run('memsgyro_sim', 'gyro_node', [
            '--ros-args', '-p', 'time_mode:=fast', '-p', 'wait_for_command:=true',
            '-p', f'duration:={DURATION}'], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        table = ros2_run('memsgyro_sim', 'rate_table', [
            '--ros-args', '-p', 'use_sim_time:=true', '-p', 'profile:=steps',
            '-p', f'step_rates:=[{RATES[0]}, {RATES[1]}]', '-p', f'step_dwell:={DWELL}',
            '-p', 'publish_rate:=200.0'], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            end = time.monotonic() + 300      # includes numba compiling the fresh install
            while gyro.poll() is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            assert gyro.poll() == 0, f'gyro_node did not finish:\n{_output(gyro)}'
            quiet = time.monotonic() + 1.0    # let the last messages arrive
            while time.monotonic() < quiet:
                executor.spin_once(timeout_sec=0.05)
        finally:
            for proc in (gyro, table):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            table_rc = table.wait(timeout=30)
            if gyro.poll() is None:
                gyro.kill()
        assert table_rc == 0, _output(table)
        executor.shutdown()
        probe.destroy_node()

    n = int(round(DURATION * 1000))
    assert len(imu) >= 0.9 * n and len(truth) >= 0.9 * n, (len(imu), len(truth))
    t = np.array([_stamp(m) for m in imu])
    rate = np.array([m.angular_velocity.x for m in imu])
    # The rate noise's variance once the drive has locked (before it: the unmeasured one).
    variance = imu[-1].angular_velocity_covariance[0]
    assert imu[0].angular_velocity_covariance[0] > 1e6 * variance
    truth_at = dict(zip((_stamp(m) for m in truth), (m.vector.x for m in truth)))
    applied = np.array([truth_at.get(s, math.nan) for s in t])
    assert np.all(np.isfinite(rate))
    for commanded in RATES:
        reached = t[np.abs(applied - commanded) < 1e-6]
        assert reached.size, f'the applied rate never reached {commanded} rad/s'
        start = max(reached[0] + SETTLE, LOCK)
        window = (t >= start) & (np.abs(applied - commanded) < 1e-6)
        span = t[window][-1] - t[window][0]
        assert span > 0.2, (commanded, span)
        mean = float(np.mean(rate[window]))
        tolerance = (SCALE_FACTOR_TOLERANCE * abs(commanded)
                     + 4.0 * math.sqrt(variance / (2.0 * ENBW * span)))
        assert mean == pytest.approx(commanded, abs=tolerance), (commanded, mean, tolerance)
        # The published covariance is the noise actually on the rate: the window's sample
        # standard deviation is within 25 % of sqrt(variance) (~70 independent samples in
        # 0.35 s at 2 ENBW: a standard error of ~9 % on the estimate).
        assert np.std(rate[window]) == pytest.approx(math.sqrt(variance), rel=0.25)
