"""End to end: a recorded midos_gyro zero-rate run, analysed, against `memsgyro mdr`.

`memsgyro simulate --out RUN.mcap` records the gyro node's topics without a ROS graph;
`memsgyro analyze` reads the file back and fits the Allan deviation. Its ARW must agree
with the linearised noise budget within 15 % (issue 5). Measured over the seeds 11-35 of
this run: the fitted ARW scattered by 3.4 % (1 sigma) about a mean 2.4 % below the budget
(the fit, started past the output filter's hump, reads N 0-2 % low: docs/noise.md), so
15 % is 3.7 sigma from that mean; 2 of the 25 records showed no -1/2 region at all (no
ARW, its bound instead; pure white noise of the same length and filter: 1 in 100). The
seed is fixed: 11 gives -3.3 %.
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
