"""ROS 2 message definitions and type hashes for MCAP schemas, built the way rosbag2 does.

``message_definition('sensor_msgs/msg/Imu')`` returns ``('ros2msg', text)`` where ``text`` is
what rosbag2 (Jazzy) stores in an MCAP Schema record: the root ``.msg`` file verbatim, then
each dependency once, depth first, in sorted order, each preceded by a line of 80 ``=`` and
``MSG: <type as written in the field>`` (see ``rosbag2_cpp``'s
``LocalMessageDefinitionSource``).

``type_hash('sensor_msgs/msg/Imu')`` returns the ``RIHS01_...`` type description hash from
``share/<pkg>/msg/<Type>.json``, as rosbag2 writes in the channel metadata ``topic_type_hash``.

Share directories are searched in this order:

1. ``<prefix>/share`` for each entry of ``AMENT_PREFIX_PATH`` (a sourced ROS install or colcon
   workspace);
2. ``sys.prefix/share`` (the PyPI ``ros-jazzy-*`` wheels install there but do not set
   ``AMENT_PREFIX_PATH``);
3. the ancestors of the Python package ``<pkg>``'s location (``/opt/ros/jazzy`` from
   ``/opt/ros/jazzy/lib/python3.12/site-packages/<pkg>``, or the venv root for the wheels).

Results are cached for the life of the process (``functools.lru_cache``); call
``clear_caches()`` after changing ``AMENT_PREFIX_PATH`` at run time.
"""

import functools
import importlib.util
import json
import os
from pathlib import Path
import re
import sys
from typing import List, Optional, Tuple

__all__ = [
    'MessageDefinitionNotFoundError',
    'clear_caches',
    'find_interface_file',
    'message_definition',
    'normalize_type_name',
    'share_directories',
    'type_hash',
]

# Same pattern as rosbag2's MSG_FIELD_TYPE_REGEX: the type token at the start of a line,
# optionally followed by an array/sequence suffix, then whitespace.  re.ASCII makes \s match
# what std::regex (ECMAScript) matches.
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)

# rosbag2's PRIMITIVE_TYPES.  (wstring and bounded strings never match the regex as a bare
# token followed by whitespace, so rosbag2 does not list them; neither do we.)
_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string',
})

_DELIMITER = '=' * 80 + '\n'

_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_2_RE = re.compile(rf'^({_ROS_NAME})/({_ROS_NAME})$')
_TYPE_3_RE = re.compile(rf'^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$')

# How many ancestors of a message package's directory may hold the install's share/.
_ANCESTOR_LEVELS = 5

# rosbag2's ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH.
_MAX_RECURSION_DEPTH = 50


class MessageDefinitionNotFoundError(LookupError):
    """No interface file (.msg / .json) was found for a ROS type."""


def _split_type_name(type_name: str) -> Tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``, meaning ``msg``) into its three parts."""
    if not isinstance(type_name, str):
        raise TypeError(f'type name must be a str, got {type(type_name).__name__}')
    match = _TYPE_3_RE.match(type_name)
    if match:
        return match.group(1), match.group(2), match.group(3)
    match = _TYPE_2_RE.match(type_name)
    if match:
        return match.group(1), 'msg', match.group(2)
    raise ValueError(
        f'ROS type name {type_name!r} not understood: expected "pkg/msg/Type" or "pkg/Type"')


def normalize_type_name(type_name: str) -> str:
    """Return the canonical ``pkg/msg/Type`` form of ``pkg/Type`` or ``pkg/msg/Type``."""
    return '/'.join(_split_type_name(type_name))


def share_directories(package: str) -> List[Path]:
    """Candidate ``share`` directories for ``package``, in search order (may not exist).

    Not cached: it reflects the current ``AMENT_PREFIX_PATH``.
    """
    candidates: List[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share')
    candidates.append(Path(sys.prefix) / 'share')
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None:
        locations = list(spec.submodule_search_locations or [])
        if not locations and spec.origin:
            locations = [str(Path(spec.origin).parent)]
        for location in locations:
            # <root>/lib/python3.X/site-packages/<pkg> (or .../dist-packages/<pkg>): <root> is
            # the 4th ancestor; look at the first few ancestors' share/, unresolved and
            # resolved (a venv may be reached through a symlink).
            for base in (Path(location), Path(location).resolve()):
                for ancestor in list(base.parents)[:_ANCESTOR_LEVELS]:
                    candidates.append(ancestor / 'share')
    unique: List[Path] = []
    for candidate in candidates:
        if candidate not in unique:
            unique.append(candidate)
    return unique


@functools.lru_cache(maxsize=None)
def find_interface_file(type_name: str, extension: str = '.msg') -> Path:
    """Path of ``share/<pkg>/<ns>/<Type><extension>`` for ``type_name``.

    Raises ``MessageDefinitionNotFoundError`` naming the type and the directories searched.
    """
    package, namespace, name = _split_type_name(type_name)
    searched = share_directories(package)
    for share in searched:
        path = share / package / namespace / (name + extension)
        if path.is_file():
            return path
    raise MessageDefinitionNotFoundError(
        f'no {extension} file for ROS type {type_name!r}: looked for '
        f'{package}/{namespace}/{name}{extension} under '
        + ', '.join(str(s) for s in searched)
        + ' (is the package installed? is AMENT_PREFIX_PATH set?)')


def _read_verbatim(path: Path) -> str:
    # Bytes, then decode: no newline translation, comments and trailing whitespace kept.
    return path.read_bytes().decode('utf-8')


def _dependencies(text: str, package: str) -> List[str]:
    """Field types of a .msg text that are not primitives, sorted, as rosbag2 parses them."""
    deps = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> Tuple[str, str]:
    """Return ``('ros2msg', full_text)`` for ``type_name`` (``pkg/msg/Type``).

    The text is byte-for-byte what rosbag2 Jazzy writes as the Schema ``data``.  Raises
    ``MessageDefinitionNotFoundError`` when the root or a dependency ``.msg`` is missing and
    ``ValueError`` when the type name is malformed.
    """
    seen = set()

    def expand(dep_type: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(
                f'reached max recursion depth resolving definition of {type_name!r}')
        try:
            path = find_interface_file(dep_type, '.msg')
        except MessageDefinitionNotFoundError as exc:
            if dep_type == type_name:
                raise
            raise MessageDefinitionNotFoundError(
                f'while building the definition of {type_name!r}: {exc}') from None
        text = _read_verbatim(path)
        package = _split_type_name(dep_type)[0]
        result = text
        for dep in _dependencies(text, package):
            # rosbag2 keys "seen" on the name as written (std_msgs/Header), not normalized.
            if dep in seen:
                continue
            seen.add(dep)
            result += '\n' + _DELIMITER + 'MSG: ' + dep + '\n' + expand(dep, depth - 1)
        return result

    return 'ros2msg', expand(type_name, _MAX_RECURSION_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01 type description hash of ``type_name`` from ``share/<pkg>/msg/<Type>.json``."""
    path = find_interface_file(type_name, '.json')
    wanted = normalize_type_name(type_name)
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
        hashes = data['type_hashes']
    except (ValueError, KeyError, TypeError) as exc:
        raise MessageDefinitionNotFoundError(
            f'{path} has no type_hashes for {type_name!r}: {exc}') from None
    chosen: Optional[str] = None
    for entry in hashes:
        if entry.get('type_name') == wanted:
            chosen = entry.get('hash_string')
            break
    if chosen is None and hashes:
        chosen = hashes[0].get('hash_string')  # the root type comes first
    if not chosen or not str(chosen).startswith('RIHS01_'):
        raise MessageDefinitionNotFoundError(f'no RIHS01 hash for {type_name!r} in {path}')
    return str(chosen)


def clear_caches() -> None:
    """Forget cached lookups (e.g. after changing ``AMENT_PREFIX_PATH``)."""
    find_interface_file.cache_clear()
    message_definition.cache_clear()
    type_hash.cache_clear()
