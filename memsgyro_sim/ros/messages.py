"""Conversion between the simulator's numbers and ROS 2 messages; topic names, types and QoS.

No physics here: ``OutputMessages`` turns the rows of a ``GyroSamples`` chunk into the
messages the gyro publishes, and the ``*_from_*`` helpers read command messages back into
numpy vectors.  All values SI, all vectors in the sensor frame (``frame_id``).

Covariance convention on ``imu/data_raw`` (REP 145, sensor_msgs/Imu comments):

- ``orientation_covariance[0] = -1`` and ``linear_acceleration_covariance[0] = -1``: the
  gyroscope reports neither (REP 145: "If a data field is unreported, the first element (0)
  of the covariance matrix should be set to -1").
- ``angular_velocity`` is reported.  The sensitive axis (``rate_axis``) carries the measured
  rate and, on the diagonal, the variance of the published rate noise
  (``GyroSimulator.rate_variance``).  The other two axes are not measured: their value is
  0.0 with a diagonal variance of ``unmeasured_variance`` (the node uses the square of the
  largest frame rate it accepts, ``max_frame_rate``), so a filter that honours covariances
  gives them no weight, and they never read as an exact zero rate with zero variance.
  Off-diagonal terms are 0 (the channels are independent). Once the proof mass has pulled
  in, the sensitive axis measures nothing either: from that sample on it carries
  ``unmeasured_variance`` too (the fault itself is on ``/diagnostics``).

``rate`` and ``quadrature`` (Vector3Stamped, no covariance field) carry NaN on the two
unmeasured axes for the same reason: a NaN says "not measured", a 0.0 would say "no rotation".
"""

from typing import Iterator, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
import numpy as np
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

__all__ = [
    'CLOCK_QOS', 'COMMAND_QOS', 'COMMAND_TOPICS', 'DIAGNOSTICS_QOS', 'DIAGNOSTICS_TOPIC',
    'DRIVE_STATE_NAMES', 'OUTPUT_QOS', 'OUTPUT_TOPICS', 'OutputMessages', 'clock_message',
    'imu_from_message', 'ns_from_time', 'time_from_ns', 'type_name', 'unreported',
    'vector3_stamped', 'vector_from_vector3',
]

OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Reliable, so both reliable and sensor-data (best-effort) subscribers connect.  Depth 100:
one loop step may publish up to 0.1 s of samples at once (realtime catch-up, an external
/clock step), which a keep-last-10 writer would overwrite before a busy reader got them."""
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
"""As diagnostic_updater: reliable, depth 1."""
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""Reliable depth 1 matches rclpy's best-effort /clock subscription and reliable ones."""

DIAGNOSTICS_TOPIC = '/diagnostics'

# Relative topic names -> message class, as published / subscribed by the gyro node.
OUTPUT_TOPICS = {
    'imu/data_raw': Imu,
    'rate': Vector3Stamped,
    'quadrature': Vector3Stamped,
    'truth/angular_velocity': Vector3Stamped,
    'proof_mass/state': JointState,
    'proof_mass/pose': PoseStamped,
    'drive/state': JointState,
}
COMMAND_TOPICS = {
    'frame/angular_velocity': Vector3Stamped,
    'frame/linear_acceleration': Vector3Stamped,
    'frame/imu': Imu,
    'drive/voltage': Float64,
    'drive/bias': Float64,
}

DRIVE_STATE_NAMES = ('amplitude', 'frequency', 'agc_voltage', 'locked')
"""drive/state JointState names; ``position`` holds amplitude [m], frequency [Hz], AGC
voltage [V] and lock (1.0 locked, 0.0 not); ``velocity`` and ``effort`` are NaN (unused).
They are not left empty: rclpy (Fast-CDR) serializes an empty float64 sequence before the
end of a message with 8 trailing bytes that are not initialised, which rosbags refuses
("CDR message size mismatch") and which differ from run to run."""
_UNUSED = [float('nan')] * len(DRIVE_STATE_NAMES)


def type_name(cls) -> str:
    """``pkg/msg/Type`` of a generated message class."""
    module = cls.__module__.split('.')
    return f'{module[0]}/msg/{cls.__name__}'


def time_from_ns(t_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (>= 0)."""
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def ns_from_time(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def clock_message(t_ns: int) -> Clock:
    return Clock(clock=time_from_ns(t_ns))


def vector3_stamped(t_ns: int, frame_id: str, v: Sequence[float]) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp = time_from_ns(t_ns)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = (float(v[0]), float(v[1]), float(v[2]))
    return msg


def vector_from_vector3(v) -> np.ndarray:
    """(3,) array from a geometry_msgs/Vector3."""
    return np.array([v.x, v.y, v.z], float)


def _one_axis(value: float, axis: int) -> Tuple[float, float, float]:
    out = [float('nan')] * 3
    out[axis] = float(value)
    return tuple(out)


class OutputMessages:
    """Builds the per-sample output messages of the gyro node from ``GyroSamples``."""

    def __init__(self, frame_id: str, rate_axis: int, rate_variance: float,
                 unmeasured_variance: float, dof_names: Sequence[str]) -> None:
        self.frame_id = frame_id
        self.rate_axis = int(rate_axis)
        self.dof_names = list(dof_names)
        cov = np.diag([float(unmeasured_variance)] * 3)
        self._dead_covariance = cov.ravel().tolist()             # after pull-in
        cov[self.rate_axis, self.rate_axis] = float(rate_variance)
        self._angular_covariance = cov.ravel().tolist()
        self._unreported = [-1.0] + [0.0] * 8

    def _stamped(self, msg, stamp: Time):
        msg.header.stamp = stamp
        msg.header.frame_id = self.frame_id
        return msg

    def imu(self, stamp: Time, rate: float, pulled_in: bool = False) -> Imu:
        msg = self._stamped(Imu(), stamp)
        w = [0.0, 0.0, 0.0]
        w[self.rate_axis] = float(rate)
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = w
        msg.angular_velocity_covariance = (self._dead_covariance if pulled_in
                                           else self._angular_covariance)
        msg.orientation_covariance = self._unreported
        msg.linear_acceleration_covariance = self._unreported
        return msg

    def _vector(self, stamp: Time, v: Sequence[float]) -> Vector3Stamped:
        msg = self._stamped(Vector3Stamped(), stamp)
        msg.vector.x, msg.vector.y, msg.vector.z = (float(v[0]), float(v[1]), float(v[2]))
        return msg

    def messages(self, samples, stamps_ns: Sequence[int],
                 rows: Optional[Sequence[int]] = None
                 ) -> Iterator[Tuple[int, List[Tuple[str, object]]]]:
        """Yield ``(t_ns, [(topic, message), ...])`` for the ``rows`` of ``samples``.

        ``stamps_ns[i]`` is the stamp of row ``i``; ``rows`` defaults to every row.
        """
        # Pose orientation: A_Fm = Rx(t1) Ry(t2) Rz(t3) (memsgyro_sim.model.kinematics) is
        # scipy's intrinsic 'XYZ' sequence; as_quat() gives (x, y, z, w).
        rows = range(len(stamps_ns)) if rows is None else rows
        if not len(rows):
            return
        quats = Rotation.from_euler(
            'XYZ', np.asarray(samples.position)[np.asarray(rows, int), :3]).as_quat()
        for k, i in enumerate(rows):
            t_ns = stamps_ns[i]
            stamp = time_from_ns(t_ns)
            pos = samples.position[i]
            state = self._stamped(JointState(), stamp)
            state.name = self.dof_names
            state.position = [float(v) for v in pos]
            state.velocity = [float(v) for v in samples.velocity[i]]
            state.effort = [float(v) for v in samples.effort[i]]
            pose = self._stamped(PoseStamped(), stamp)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
                float(pos[3]), float(pos[4]), float(pos[5]))
            q = pose.pose.orientation
            q.x, q.y, q.z, q.w = (float(v) for v in quats[k])
            drive = self._stamped(JointState(), stamp)
            drive.name = list(DRIVE_STATE_NAMES)
            drive.position = [float(samples.drive_amplitude[i]),
                              float(samples.drive_frequency[i]),
                              float(samples.agc_voltage[i]),
                              1.0 if samples.locked[i] else 0.0]
            drive.velocity = _UNUSED
            drive.effort = _UNUSED
            yield t_ns, [
                ('imu/data_raw', self.imu(stamp, samples.rate[i], samples.pulled_in[i])),
                ('rate', self._vector(stamp, _one_axis(samples.rate[i], self.rate_axis))),
                ('quadrature', self._vector(
                    stamp, _one_axis(samples.quadrature[i], self.rate_axis))),
                ('truth/angular_velocity', self._vector(stamp, samples.truth[i])),
                ('proof_mass/state', state),
                ('proof_mass/pose', pose),
                ('drive/state', drive),
            ]


def unreported(covariance: Sequence[float]) -> bool:
    """REP 145: element 0 of a covariance set to -1 marks the field as unreported."""
    return abs(float(covariance[0]) + 1.0) < 1e-9


def imu_from_message(msg) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(angular velocity, linear acceleration) of a sensor_msgs/Imu; None where unreported."""
    w = None if unreported(msg.angular_velocity_covariance) else np.array(
        [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z])
    f = None if unreported(msg.linear_acceleration_covariance) else np.array(
        [msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z])
    return w, f
