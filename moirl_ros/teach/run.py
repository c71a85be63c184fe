"""``moirl teach`` (also ``make teach``): the whole teaching loop with the page in the browser.

Starts sim_node, hand_guide, demo_recorder (``mode: service``: the page's Record and Stop),
irl_node, the learner mpc_node (waiting until Execute) and teach_ui as separate processes,
prints the page's URL, and stops every one of them on Ctrl-C. Each run keeps its logs, the
takes' bag and the learner's state in ``runs/teach/<time>/`` (docs/teaching.md).
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys
import time

from moirl_ros.argtypes import positive_float
from moirl_ros.nodes.teach_ui import PAGE_READY
from moirl_ros.ros_domain import UDP_LOOPBACK_PROFILE, use_local_domain, use_udp_loopback
from moirl_ros.teaching_demo import DemoError, new_run_dir, Processes, ROOT

__all__ = ['main', 'start', 'wait_for_page']


def start(processes: Processes, *, run_dir: pathlib.Path, scene_file: pathlib.Path, host: str,
          port: int, page_rate: float = 30.0) -> None:
    """Start the loop's nodes as processes (see the module docstring).

    Args:
        processes: where they run (their logs go to its directory).
        run_dir: the run's directory: the takes' bag, irl_node's state.
        scene_file: sim_node's scene.
        host: the page's bind address.
        port: the page's port.
        page_rate: the page's frames per second.
    """
    ros = ('--ros-args', '--log-level', 'info')
    processes.start('sim', 'sim_node', *ros, '-p', f'scene_file:={scene_file}')
    processes.start('guide', 'hand_guide', *ros)
    processes.start('recorder', 'demo_recorder', *ros, '-p', 'mode:=service',
                    '-p', f'bag_path:={run_dir / "takes_bag"}')
    processes.start('irl', 'irl_node', *ros, '-p', f'state_dir:={run_dir / "irl_state"}')
    processes.start('mpc', 'mpc_node', *ros, '-p', 'enabled:=false')
    processes.start('ui', 'teach_ui', *ros, '-p', f'host:={host}', '-p', f'port:={port}',
                    '-p', f'page_rate:={page_rate}')


def wait_for_page(processes: Processes, *, timeout: float = 60.0) -> None:
    """Wait until teach_ui serves the page.

    Raises:
        DemoError: a process exited, or the page did not come within ``timeout`` s.
    """
    end = time.monotonic() + timeout
    while not processes.logged('ui', PAGE_READY):
        processes.check()
        if time.monotonic() > end:
            raise DemoError(f'teach_ui did not serve the page within {timeout:g} s; see '
                            f'{processes.log_dir / "ui.log"}')
        time.sleep(0.2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='moirl teach', description=__doc__.splitlines()[0])
    parser.add_argument('--scene', type=pathlib.Path, default=ROOT / 'config' / 'kuka.yaml',
                        help="sim_node's scene file (default config/kuka.yaml)")
    parser.add_argument('--host', default='127.0.0.1',
                        help="the page's bind address (default 127.0.0.1: this computer only; "
                        '0.0.0.0 opens it to the network, see docs/teaching.md#exposure)')
    parser.add_argument('--port', type=int, default=8080, help="the page's port (default 8080)")
    parser.add_argument('--page-rate', type=positive_float, default=30.0,
                        help='frames per second of the page (default 30)')
    parser.add_argument('--runs', type=pathlib.Path, default=pathlib.Path('runs'),
                        help='where runs/teach/<time>/ goes (default runs)')
    args = parser.parse_args(argv)
    if not args.scene.is_file():
        print(f'moirl teach: error: --scene {args.scene}: no such file', file=sys.stderr)
        return 2
    if not 1 <= args.port <= 65535:
        print(f'moirl teach: error: --port {args.port}: not a TCP port (1-65535)',
              file=sys.stderr)
        return 2
    udp = use_udp_loopback()
    domain = use_local_domain()
    try:
        run_dir = new_run_dir(args.runs.resolve() / 'teach')
    except OSError as exc:
        print(f'moirl teach: error: --runs {args.runs}: {exc.strerror or exc}', file=sys.stderr)
        return 2
    processes = Processes(run_dir / 'logs')
    try:
        start(processes, run_dir=run_dir, scene_file=args.scene.resolve(), host=args.host,
              port=args.port, page_rate=args.page_rate)
        wait_for_page(processes)
        shown = 'localhost' if args.host in ('127.0.0.1', '::1') else args.host
        print(f'teaching page: http://{shown}:{args.port}   (Ctrl-C stops everything)\n'
              f'ROS_DOMAIN_ID={domain}' + (f' (Fast DDS on loopback over UDP: '
                                           f'{UDP_LOOPBACK_PROFILE.name})' if udp else '')
              + f'; logs, takes and weights in {run_dir}', flush=True)
        while True:
            processes.check()
            time.sleep(0.5)
    except KeyboardInterrupt:
        print('stopping every process', file=sys.stderr)
        return 0
    except DemoError as exc:
        print(f'moirl teach: {exc}', file=sys.stderr)
        return exc.status
    finally:
        processes.stop_all()


if __name__ == '__main__':
    with contextlib.suppress(BrokenPipeError):
        sys.exit(main())
