"""``softhand sim``: run the simulated water-hydraulic rig in this process until SIGTERM or Ctrl-C."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_RIG = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sim",
        help="run the simulated rig (Modbus TCP/RTU, valve board, control channel, camera)",
        description=(
            "Serve the simulated rig's register map over Modbus TCP (and optionally RTU over TCP, RTU on a "
            "pseudo-terminal, the line-based valve board on a pseudo-terminal). Prints one 'name: address' "
            "line per endpoint, then 'ready'. Binds to loopback unless --host says otherwise."
        ),
    )
    p.add_argument(
        "--rig", type=Path, default=DEFAULT_RIG, help="rig.toml to serve (default: examples/rigs/sim.toml)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--port", type=int, default=5020, help="Modbus TCP port; 0 picks a free one (default 5020)"
    )
    p.add_argument("--rtu-pty", action="store_true", help="also serve Modbus RTU on a pseudo-terminal")
    p.add_argument(
        "--rtu-tcp-port", type=int, default=None, help="also serve RTU framing over TCP on this port"
    )
    p.add_argument("--board-pty", action="store_true", help="also serve the line-based valve board on a pty")
    p.add_argument("--control-port", type=int, default=0, help="control channel port (default: a free one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the plant's noise (default 0)")
    p.add_argument("--no-camera", action="store_true", help="do not start the simulated camera")
    p.add_argument(
        "--camera-port", type=int, default=8081, help="camera HTTP port (default 8081; 0 picks a free one)"
    )
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (default 30)")
    p.add_argument(
        "--realtime-priority",
        type=int,
        default=30,
        metavar="N",
        help="SCHED_FIFO priority 1..98 of the device's threads, so the simulated board answers on time "
        "on a busy host as hardware would; 0: normal scheduling (default 30; without the right to it, "
        "the sim says so and runs normally)",
    )
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop (vented) when the process that started this one ends, however it ended",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: only this command loads these, so `softhand --help` and the others start fast
    from hal.config import load_rig
    from sim.app import SimOptions, run_sim

    config = load_rig(args.rig)
    options = SimOptions(
        host=args.host,
        port=args.port,
        rtu_pty=args.rtu_pty,
        rtu_tcp_port=args.rtu_tcp_port,
        board_pty=args.board_pty,
        control_port=args.control_port,
        seed=args.seed,
        camera=not args.no_camera,
        camera_port=args.camera_port,
        fps=args.fps,
        realtime_priority=args.realtime_priority,
        exit_with_parent=args.exit_with_parent,
    )
    if not 0 <= args.realtime_priority <= 98:
        print(f"softhand sim: --realtime-priority {args.realtime_priority}: must be 0..98", file=sys.stderr)
        return 2
    return run_sim(config, options)
