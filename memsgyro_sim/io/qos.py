"""``offered_qos_profiles`` YAML for MCAP channel metadata, in rosbag2's version-9 format.

rosbag2 (``rosbag2_storage/src/rosbag2_storage/qos.cpp``) stores a YAML *sequence* with one
mapping per publisher, each with all nine keys, enum values as the rmw strings
(``rmw/src/qos_string_conversions.c``), and durations as ``{sec, nsec}``.  Its reader reads every
key unconditionally, so all nine are always written here.  The infinite duration is
``RMW_DURATION_INFINITE`` = ``{sec: 9223372036, nsec: 854775807}``.

No ROS import at module level; ``offered_qos_profiles_yaml_from_profile`` imports rclpy lazily.
"""

from typing import Any, Iterable, Optional

__all__ = [
    'INFINITE_SEC',
    'INFINITE_NSEC',
    'offered_qos_profiles_yaml',
    'offered_qos_profiles_yaml_from_profile',
    'offered_qos_profiles_yaml_from_profiles',
    'qos_entry_yaml',
]

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
_INFINITE_NS = INFINITE_SEC * 1_000_000_000 + INFINITE_NSEC  # 2**63 - 1

_HISTORY = ('keep_last', 'keep_all', 'system_default')
_RELIABILITY = ('reliable', 'best_effort', 'system_default', 'best_available')
_DURABILITY = ('volatile', 'transient_local', 'system_default', 'best_available')
_LIVELINESS = ('automatic', 'manual_by_topic', 'system_default', 'best_available')


def _check(name: str, value: str, allowed: Iterable[str]) -> str:
    allowed = tuple(allowed)
    if not isinstance(value, str) or value.lower() not in allowed:
        raise ValueError(f'QoS {name} must be one of {", ".join(allowed)}; got {value!r}')
    return value.lower()


def _duration(name: str, ns: Optional[int]) -> str:
    """``{sec: S, nsec: N}`` for ``ns`` nanoseconds; ``None`` means infinite."""
    if ns is None or ns >= _INFINITE_NS:
        return f'{{sec: {INFINITE_SEC}, nsec: {INFINITE_NSEC}}}'
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'QoS {name} must be >= 0 ns or None (infinite); got {ns}')
    return f'{{sec: {ns // 1_000_000_000}, nsec: {ns % 1_000_000_000}}}'


def qos_entry_yaml(reliability: str = 'reliable', durability: str = 'volatile',
                   history: str = 'keep_last', depth: int = 10, *,
                   liveliness: str = 'automatic',
                   deadline_ns: Optional[int] = None,
                   lifespan_ns: Optional[int] = None,
                   liveliness_lease_duration_ns: Optional[int] = None,
                   avoid_ros_namespace_conventions: bool = False) -> str:
    """Return one element of the sequence (starts with ``- ``, ends with a newline)."""
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise ValueError(f'QoS depth must be a non-negative int; got {depth!r}')
    lines = [
        f'- history: {_check("history", history, _HISTORY)}',
        f'  depth: {depth}',
        f'  reliability: {_check("reliability", reliability, _RELIABILITY)}',
        f'  durability: {_check("durability", durability, _DURABILITY)}',
        f'  deadline: {_duration("deadline", deadline_ns)}',
        f'  lifespan: {_duration("lifespan", lifespan_ns)}',
        f'  liveliness: {_check("liveliness", liveliness, _LIVELINESS)}',
        '  liveliness_lease_duration: '
        + _duration('liveliness_lease_duration', liveliness_lease_duration_ns),
        '  avoid_ros_namespace_conventions: '
        + ('true' if avoid_ros_namespace_conventions else 'false'),
    ]
    return '\n'.join(lines) + '\n'


def offered_qos_profiles_yaml(reliability: str = 'reliable', durability: str = 'volatile',
                              history: str = 'keep_last', depth: int = 10, **kwargs: Any) -> str:
    """Return the ``offered_qos_profiles`` value for one publisher with these policies.

    Extra keyword arguments (``liveliness``, ``deadline_ns``, ``lifespan_ns``,
    ``liveliness_lease_duration_ns``, ``avoid_ros_namespace_conventions``) go to
    ``qos_entry_yaml``; durations default to infinite, liveliness to ``automatic``.
    Raises ``ValueError`` for a policy string rmw does not know.
    """
    return qos_entry_yaml(reliability, durability, history, depth, **kwargs)


def _profile_entry(profile: Any) -> str:
    from rclpy.qos import LivelinessPolicy  # lazy: this module is usable without ROS

    def policy_name(value: Any) -> str:
        return value.name.lower()

    def duration_ns(value: Any) -> Optional[int]:
        ns = int(value.nanoseconds)
        # 0 is RMW_DURATION_UNSPECIFIED ("use the default"), which DDS resolves to infinite;
        # that is what rosbag2 records for a default-constructed publisher.
        if ns <= 0 or ns >= _INFINITE_NS:
            return None
        return ns

    liveliness = profile.liveliness
    if liveliness == LivelinessPolicy.SYSTEM_DEFAULT:
        # rclpy's default QoSProfile leaves liveliness at SYSTEM_DEFAULT; the DDS default,
        # and what rosbag2 sees offered by such a publisher, is AUTOMATIC.
        liveliness = LivelinessPolicy.AUTOMATIC
    return qos_entry_yaml(
        reliability=policy_name(profile.reliability),
        durability=policy_name(profile.durability),
        history=policy_name(profile.history),
        depth=int(profile.depth),
        liveliness=policy_name(liveliness),
        deadline_ns=duration_ns(profile.deadline),
        lifespan_ns=duration_ns(profile.lifespan),
        liveliness_lease_duration_ns=duration_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def offered_qos_profiles_yaml_from_profile(profile: Any) -> str:
    """``offered_qos_profiles`` YAML for one ``rclpy.qos.QoSProfile`` (imports rclpy lazily).

    Unspecified (0) durations are written as infinite and ``SYSTEM_DEFAULT`` liveliness as
    ``automatic``, i.e. what the DDS layer offers for them; other policies are written as set
    (``system_default`` stays ``system_default``).
    """
    return _profile_entry(profile)


def offered_qos_profiles_yaml_from_profiles(profiles: Iterable[Any]) -> str:
    """Return the sequence for several publishers on one topic (``''`` if none)."""
    return ''.join(_profile_entry(p) for p in profiles)
