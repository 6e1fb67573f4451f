"""memsgyro_sim.jit's view of numba's cache: what the node's first-start notice relies on."""

import numpy as np

from memsgyro_sim.jit import compiled
from memsgyro_sim.sim.filters import butter_sos, sos_step


def test_a_kernel_once_called_is_in_the_cache_and_an_unknown_one_is_not(monkeypatch, tmp_path):
    sos = butter_sos(2, 10.0, 1000.0)
    sos_step(sos, np.zeros((1, 2)), 1.0)             # compiles or loads, and caches
    assert compiled('sim.filters', 'sos_step')
    assert not compiled('sim.filters', 'no_such_kernel')
    # Under NUMBA_CACHE_DIR numba keeps its index files in a tree of its own.
    (tmp_path / 'deep' / 'dir').mkdir(parents=True)
    (tmp_path / 'deep' / 'dir' / 'filters.elsewhere-12.py311.nbi').write_bytes(b'')
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path))
    assert compiled('sim.filters', 'elsewhere')
    monkeypatch.delenv('NUMBA_CACHE_DIR')
    assert not compiled('sim.filters', 'elsewhere')
