"""The gyro's output messages as CDR bytes (io/cdr.py, ros/messages.py) against rclpy and rosbags.

For every output topic, chunks of random samples are encoded by ``OutputMessages`` and
compared with reference messages built here field by field with rclpy's generated classes,
from the conventions of docs/ros-interface.md:
- the bytes have rclpy's length and differ from ``serialize_message``'s only where ours are
  zero: the alignment padding, which Fast-CDR leaves uninitialised;
- rclpy's ``deserialize_message`` and rosbags' deserializer (an independent reader) give the
  reference's fields back, NaN for NaN.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from scipy.spatial.transform import Rotation

from geometry_msgs.msg import PoseStamped, Vector3Stamped
from memsgyro_sim.io.cdr import CdrLayout
from memsgyro_sim.ros.messages import DRIVE_STATE_NAMES, OUTPUT_TOPICS, OutputMessages
from memsgyro_sim.sim.gyro import GyroSamples
from sensor_msgs.msg import Imu, JointState

DOF = ['theta1', 'theta2', 'theta3', 'x', 'y', 'z']
FULL_SCALE = 1.0       # rad/s: random_samples' rates are standard normals, a third beyond
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def random_samples(n: int, seed: int) -> GyroSamples:
    rng = np.random.default_rng(seed)
    s = GyroSamples.empty(n)
    for name in ('t', 'rate', 'quadrature', 'drive_amplitude', 'drive_frequency',
                 'agc_voltage', 'min_gap_fraction'):
        getattr(s, name)[:] = rng.standard_normal(n)
    for name in ('truth', 'position', 'velocity', 'effort'):
        getattr(s, name)[:] = rng.standard_normal(getattr(s, name).shape)
    s.locked[:] = rng.random(n) < 0.5
    s.pulled_in[:] = rng.random(n) < 0.3
    return s


def header(msg, t_ns: int, frame_id: str):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    return msg


def vector(t_ns, frame_id, v):
    msg = header(Vector3Stamped(), t_ns, frame_id)
    msg.vector.x, msg.vector.y, msg.vector.z = (float(x) for x in v)
    return msg


def joint_state(t_ns, frame_id, names, position, velocity, effort):
    msg = header(JointState(), t_ns, frame_id)
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = (
        [float(x) for x in v] for v in (position, velocity, effort))
    return msg


def reference(s: GyroSamples, i: int, t_ns: int, frame_id: str, axis: int,
              rate_var: float, dead_var: float) -> dict:
    """The seven messages of sample i, as docs/ros-interface.md describes them."""
    imu = header(Imu(), t_ns, frame_id)
    w = [0.0, 0.0, 0.0]
    w[axis] = float(s.rate[i])
    imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = w
    cov = [0.0] * 9
    for k in range(3):
        measured = k == axis and not s.pulled_in[i] and abs(s.rate[i]) <= FULL_SCALE
        cov[4 * k] = rate_var if measured else dead_var
    imu.angular_velocity_covariance = cov
    imu.orientation_covariance = [-1.0] + [0.0] * 8          # REP 145: unreported
    imu.linear_acceleration_covariance = [-1.0] + [0.0] * 8
    one_axis = [float('nan')] * 3
    one_axis[axis] = s.rate[i]
    quad = [float('nan')] * 3
    quad[axis] = s.quadrature[i]
    pose = header(PoseStamped(), t_ns, frame_id)
    p = pose.pose.position
    p.x, p.y, p.z = (float(x) for x in s.position[i, 3:])
    q = pose.pose.orientation
    q.x, q.y, q.z, q.w = (float(x) for x in Rotation.from_euler(
        'XYZ', s.position[i, :3]).as_quat())
    nan4 = [float('nan')] * 4
    return {
        'imu/data_raw': imu,
        'rate': vector(t_ns, frame_id, one_axis),
        'quadrature': vector(t_ns, frame_id, quad),
        'truth/angular_velocity': vector(t_ns, frame_id, s.truth[i]),
        'proof_mass/state': joint_state(t_ns, frame_id, DOF, s.position[i], s.velocity[i],
                                        s.effort[i]),
        'proof_mass/pose': pose,
        'drive/state': joint_state(
            t_ns, frame_id, DRIVE_STATE_NAMES,
            [s.drive_amplitude[i], s.drive_frequency[i], s.agc_voltage[i],
             1.0 if s.locked[i] else 0.0], nan4, nan4),
    }


def assert_same_fields(ours, ref, path=''):
    """Field by field of the rclpy reference, NaN equal to NaN, nested messages recursively;
    ours an rclpy message or a rosbags one (a dataclass with the same field names)."""
    if hasattr(ref, 'get_fields_and_field_types'):
        for name in ref.get_fields_and_field_types():
            assert_same_fields(getattr(ours, name), getattr(ref, name), f'{path}.{name}')
    elif isinstance(ref, (str, int)) or (
            isinstance(ref, (list, tuple)) and ref and isinstance(ref[0], str)):
        assert ours == ref, path
    else:
        np.testing.assert_array_equal(np.asarray(ours, float), np.asarray(ref, float),
                                      err_msg=path)


@pytest.mark.parametrize('frame_id, axis', [('imu_link', 0), ('g', 1), ('gyro', 2), ('', 0),
                                            ('lien_été', 1)])
def test_output_messages_match_rclpy_and_rosbags(frame_id, axis):
    n = 40
    s = random_samples(n, seed=axis + len(frame_id))
    stamps = [int(t) for t in np.cumsum(np.full(n, 1_000_000)) + 3_999_000_000]
    rows = [0, 3, 4, 17, 39]
    out = OutputMessages(frame_id, axis, 2.5e-7, 1.2e3, DOF, FULL_SCALE)
    got = list(out.messages(s, stamps, rows))
    assert [t for t, _ in got] == [stamps[i] for i in rows]
    for (t_ns, group), i in zip(got, rows):
        assert [topic for topic, _ in group] == list(OUTPUT_TOPICS)
        ref = reference(s, i, t_ns, frame_id, axis, 2.5e-7, 1.2e3)
        for topic, data in group:
            cls = OUTPUT_TOPICS[topic]
            rclpy_bytes = serialize_message(ref[topic])
            assert isinstance(data, bytes) and len(data) == len(rclpy_bytes), topic
            differ = [k for k in range(len(data)) if data[k] != rclpy_bytes[k]]
            assert all(data[k] == 0 for k in differ), (topic, differ)
            assert_same_fields(deserialize_message(data, cls), ref[topic], topic)
            theirs = TYPESTORE.deserialize_cdr(data, f'{cls.__module__.split(".")[0]}/msg/'
                                                     f'{cls.__name__}')
            assert_same_fields(theirs, ref[topic], topic)


def test_frame_id_set_at_run_time_is_in_the_next_messages():
    out = OutputMessages('imu_link', 0, 1.0, 1.0, DOF)
    out.frame_id = 'a_longer_frame'
    for topic, data in next(out.messages(random_samples(1, 0), [5]))[1]:
        msg = deserialize_message(data, OUTPUT_TOPICS[topic])
        assert msg.header.frame_id == 'a_longer_frame', topic
        assert msg.header.stamp.nanosec == 5


def test_a_rate_beyond_full_scale_carries_the_unmeasured_variance():
    s = random_samples(3, 1)
    s.rate[:] = [0.5, -2.0, 1.0]
    s.pulled_in[:] = False
    out = OutputMessages('imu_link', 2, 2.5e-7, 1.2e3, DOF, FULL_SCALE)
    covariance = [deserialize_message(dict(group)['imu/data_raw'], Imu)
                  .angular_velocity_covariance[8] for _, group in out.messages(s, [1, 2, 3])]
    assert covariance == [2.5e-7, 1.2e3, 2.5e-7]       # |rate| <= full scale is measured


@pytest.mark.parametrize('needs_lock', [False, True])
def test_an_unlocked_closed_loop_sample_carries_the_unmeasured_variance(needs_lock):
    """A closed-loop gyro's output before its drive has locked is a transient, not the rate
    with the stated noise (the drive still builds up); an open-loop or direct drive never
    reports a lock, so there the flag does not count."""
    s = random_samples(3, 1)
    s.rate[:] = [0.5, 0.5, 0.5]
    s.pulled_in[:] = False
    s.locked[:] = [False, True, False]
    out = OutputMessages('imu_link', 2, 2.5e-7, 1.2e3, DOF, FULL_SCALE, needs_lock=needs_lock)
    covariance = [deserialize_message(dict(group)['imu/data_raw'], Imu)
                  .angular_velocity_covariance[8] for _, group in out.messages(s, [1, 2, 3])]
    assert covariance == ([1.2e3, 2.5e-7, 1.2e3] if needs_lock else [2.5e-7] * 3)


def test_no_rows_no_messages():
    out = OutputMessages('imu_link', 0, 1.0, 1.0, DOF)
    assert list(out.messages(random_samples(3, 0), [1, 2, 3], [])) == []


def test_layout_refuses_values_that_do_not_match_its_fields():
    layout = CdrLayout().header('f').float64('v', 3)
    with pytest.raises(ValueError, match='the layout has'):
        layout.encode(1, {'sec': 0, 'nanosec': 0})
    with pytest.raises(ValueError, match='twice'):
        CdrLayout().float64('v').float64('v')
