"""Emulation of ``ros2 run`` executable lookup, for tests on machines without ros2cli.

ros2cli finds ``ros2 run <package> <name>`` like this (ros2pkg.api.get_executable_paths and
ros2run.api.get_executable_path, Jazzy):

1. the package prefix is the first entry of ``AMENT_PREFIX_PATH`` that holds the ament index
   marker file ``share/ament_index/resource_index/packages/<package>``;
2. ``<prefix>/lib/<package>`` is walked (sub-directories whose name starts with ``.`` are
   skipped) for files with the executable bit;
3. the file whose basename equals ``<name>`` is the executable; more than one is an error.

The environment is passed explicitly (e.g. the one obtained by sourcing a colcon
``install/setup.sh``) instead of being read from ``os.environ``.
"""

import os
import subprocess

RESOURCE_INDEX = os.path.join('share', 'ament_index', 'resource_index')


class PackageNotFound(LookupError):
    """No prefix in AMENT_PREFIX_PATH has the package's ament index marker."""


class ExecutableNotFound(LookupError):
    """The package prefix has no executable with the requested name."""


class MultipleExecutables(LookupError):
    """More than one executable with the requested basename (ros2 run refuses those too)."""


def find_prefix(package, env):
    """Return the first AMENT_PREFIX_PATH entry of ``env`` that has the ``packages`` marker."""
    search = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if not search:
        raise PackageNotFound(
            "Environment variable 'AMENT_PREFIX_PATH' is not set or empty; cannot find "
            f'package {package!r}')
    for prefix in search:
        if os.path.isfile(os.path.join(prefix, RESOURCE_INDEX, 'packages', package)):
            return prefix
    raise PackageNotFound(f'package {package!r} not found in AMENT_PREFIX_PATH={search}')


def executable_paths(package, env):
    """List the executables ros2cli sees for ``package``: sorted walk of ``<prefix>/lib/<pkg>``."""
    base = os.path.join(find_prefix(package, env), 'lib', package)
    found = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith('.'))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def find_executable(package, name, env):
    """Return the path ``ros2 run <package> <name>`` would execute under environment ``env``."""
    matches = [p for p in executable_paths(package, env) if os.path.basename(p) == name]
    if not matches:
        raise ExecutableNotFound(f'No executable {name!r} found in package {package!r}')
    if len(matches) > 1:
        raise MultipleExecutables(f'Multiple executables {name!r} in {package!r}: {matches}')
    return matches[0]


def ros2_run(package, name, args=(), env=None, **popen_kwargs):
    """Start ``ros2 run <package> <name> <args...>`` as a :class:`subprocess.Popen`.

    ``env`` is used both for the lookup and for the child process (like ros2run, which
    passes its own environment on). Extra keyword arguments go to Popen.
    """
    env = dict(os.environ if env is None else env)
    path = find_executable(package, name, env)
    return subprocess.Popen([path, *args], env=env, **popen_kwargs)
