"""End to end: a recorded midos_gyro zero-rate run, analysed, against `memsgyro mdr`.

`memsgyro simulate --out RUN.mcap` records the gyro node's topics without a ROS graph;
`memsgyro analyze` reads the file back and fits the Allan deviation. Its ARW must agree
with the linearised noise budget within 15 % (issue 5): over 12 s of 1 kHz output the
overlapping Allan deviation at tau = 1 s has about 2 x 12 equivalent degrees of freedom at
its fitted white-noise line, so the fitted ARW scatters by a few percent.
"""

import json

import pytest

from memsgyro_sim.cli import main


@pytest.mark.slow
def test_recorded_zero_rate_arw_matches_the_budget(tmp_path, capsys):
    run = tmp_path / 'zero_rate.mcap'
    assert main(['simulate', '--duration', '12.5', '--seed', '11', '--out', str(run)]) == 0
    capsys.readouterr()
    assert main(['analyze', str(run), '--json']) == 0
    measured = json.loads(capsys.readouterr().out)
    assert main(['mdr', '--json']) == 0
    budget = json.loads(capsys.readouterr().out)
    assert measured['arw_deg_rth'] == pytest.approx(budget['arw_deg_rth'], rel=0.15)
    assert measured['rate_noise_density_rad_s_rthz'] == pytest.approx(
        budget['rate_noise_density_rad_s_rthz'], rel=0.15)
