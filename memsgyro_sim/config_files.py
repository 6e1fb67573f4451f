"""Where the bundled `config/` folder is: the source tree, the ament share dir, or sys.prefix."""

import os
import sys
from functools import lru_cache
from pathlib import Path

PACKAGE = 'memsgyro_sim'


@lru_cache(maxsize=1)
def config_dir() -> Path:
    """The `config/` folder with `devices/` and the node parameter files.

    Order: the source tree next to this package (editable installs and checkouts), each
    AMENT_PREFIX_PATH entry's `share/memsgyro_sim/config` (colcon and apt installs), then
    `sys.prefix/share/memsgyro_sim/config` (pip installs, where AMENT_PREFIX_PATH is unset).
    """
    candidates = [Path(__file__).resolve().parent.parent / 'config']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE / 'config')
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    for c in candidates:
        if (c / 'devices').is_dir():
            return c
    raise FileNotFoundError('bundled config not found; looked in: '
                            + ', '.join(str(c) for c in candidates))
