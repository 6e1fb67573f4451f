"""The ROS layer's part of the ``memsgyro`` command: ``replay`` and ``simulate --out RUN.mcap``.

Only argument definitions live here, so that building the parser imports nothing heavy;
the work is in ``memsgyro_sim.ros.replay`` and ``memsgyro_sim.ros.simulate``.

    memsgyro replay FILE.mcap [--rate X] [--clock [HZ]] [--topics T ...] [--loop] [--wait S]
    memsgyro simulate [--device D] --duration S [--frame-rate WX WY WZ]
                      [--linear-acceleration AX AY AZ] [--drive-voltage W] [--drive-bias W]
                      [--seed N] [--drive-mode M] [--output-rate HZ] [--bandwidth HZ]
                      [--no-noise] --out RUN.mcap [--json]
"""

import argparse
from pathlib import Path

__all__ = ['MCAP_ONLY', 'MCAP_SUFFIX', 'add_replay_arguments', 'add_simulate_mcap_arguments',
           'is_mcap_run', 'run_replay', 'run_simulate_mcap']

MCAP_SUFFIX = '.mcap'
# simulate options that only an MCAP run (GyroSimulator) takes, with their defaults.
MCAP_ONLY = {'seed': 0, 'drive_mode': None, 'drive_voltage': None, 'drive_bias': None,
             'linear_acceleration': None, 'output_rate': None, 'bandwidth': None,
             'no_noise': False}
# simulate options of the state runs (.npz, .csv) that an MCAP run does not take.
STATE_ONLY = {'voltage': None, 'dt': None, 'sample_every': 1}


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('file', metavar='FILE.mcap', help='recorded run: an .mcap file or a rosbag2 '
                   'directory')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed: log time per wall '
                   'time (default 1)')
    p.add_argument('--clock', type=float, nargs='?', const=100.0, metavar='HZ',
                   help='also publish /clock in log time, HZ ticks per second of it (default '
                        '100), and before each message at its log time')
    p.add_argument('--topics', nargs='+', metavar='T', help='replay only these topics')
    p.add_argument('--loop', action='store_true', help='start again after the end')
    p.add_argument('--wait', type=float, default=5.0, metavar='S', help='wait up to S seconds '
                   'for a subscriber on every topic before the first message (default 5)')


def run_replay(args) -> int:
    from memsgyro_sim.ros.replay import replay
    return replay(args.file, rate=args.rate, clock_hz=args.clock, topics=args.topics,
                  loop=args.loop, wait_s=args.wait)


def add_simulate_mcap_arguments(p: argparse.ArgumentParser) -> None:
    """The options of an ``--out RUN.mcap`` run (the gyro node's outputs, without ROS)."""
    g = p.add_argument_group('with --out RUN.mcap: a GyroSimulator run recorded like gyro_node')
    g.add_argument('--linear-acceleration', nargs=3, metavar=('AX', 'AY', 'AZ'),
                   help='frame acceleration per axis [m/s^2], a number or a waveform each '
                        '(specific force = this - gravity, gravity 9.80665 down -z)')
    g.add_argument('--drive-voltage', metavar='WAVEFORM', help='drive set-point [V] (default: '
                   "the device file's)")
    g.add_argument('--drive-bias', metavar='WAVEFORM', help='drive DC bias [V] (default: the '
                   "device file's)")
    g.add_argument('--seed', type=int, default=0, help='random seed, >= 0 (default 0)')
    g.add_argument('--drive-mode', choices=('closed_loop', 'open_loop', 'direct'),
                   help="drive mode (default: the device file's)")
    g.add_argument('--output-rate', type=float, metavar='HZ', help="output sample rate "
                   "(default: the device file's)")
    g.add_argument('--bandwidth', type=float, metavar='HZ', help="rate bandwidth (default: the "
                   "device file's)")
    g.add_argument('--no-noise', action='store_true', help='switch every noise source off')


def _given(args, defaults) -> list:
    return ['--' + k.replace('_', '-') for k, v in defaults.items()
            if getattr(args, k, v) != v]


def is_mcap_run(args) -> bool:
    """True for ``--out RUN.mcap``; raise ValueError for options of the other kind of run."""
    mcap = Path(args.out).suffix.lower() == MCAP_SUFFIX
    wrong = _given(args, STATE_ONLY if mcap else MCAP_ONLY)
    if wrong:
        kind = ('the .npz/.csv state runs' if mcap else f'{MCAP_SUFFIX} runs')
        raise ValueError(f'{", ".join(wrong)}: only for {kind}')
    return mcap


def run_simulate_mcap(args) -> int:
    from memsgyro_sim.ros.simulate import simulate_mcap
    return simulate_mcap(args)
