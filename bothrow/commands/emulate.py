"""``bothrow emulate``: serve a simulated cell over the real cell's robot, camera and feed."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``emulate`` subcommand."""
    from bothrow.cell import rapid

    p = sub.add_parser(
        "emulate",
        help="emulate the real cell (robot protocol, bucket camera, conveyor feed)",
        description=(
            "Serve the robot protocol on HOST:PORT, the bucket camera as an MJPEG stream on "
            "http://HOST:PORT+1/bucket.mjpg and the conveyor feed on HOST:PORT+2, backed by a "
            "simulator. Runs until interrupted."
        ),
    )
    p.add_argument("--sim", default="projectile", help="simulator name (projectile, rim, ...)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (loopback)")
    p.add_argument("--port", type=int, default=5500, help="robot port (camera +1, conveyor +2)")
    p.add_argument("--camera-port", type=int, default=None, help="camera port (default PORT+1)")
    p.add_argument("--conveyor-port", type=int, default=None, help="conveyor port (default PORT+2)")
    p.add_argument(
        "--allow-remote", action="store_true", help="permit a --host other than loopback"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulator and the noise")
    p.add_argument("--fps", type=float, default=30.0, help="camera frames per second")
    p.add_argument(
        "--object-period", type=float, default=1.0, help="seconds between conveyor objects"
    )
    p.add_argument("--move-time", type=float, default=0.3, help="seconds from ACK to DONE")
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        help="seconds of client silence before the robot drops it (default "
        f"{rapid.IDLE_TIMEOUT:g}, the module's IDLE_TIMEOUT)",
    )
    p.add_argument(
        "--throw-timeout",
        type=float,
        default=None,
        help="seconds a throw may take before FAIL timeout (default "
        f"{rapid.THROW_TIMEOUT:g}, the module's THROW_TIMEOUT)",
    )
    p.add_argument(
        "--protocol",
        type=int,
        default=None,
        help="newest robot protocol version to speak (2: DONE carries the cycle time; 1: an "
        "older module without it; default: the newest)",
    )
    p.add_argument("--noise", type=float, default=2.0, help="camera noise, grey levels")
    p.add_argument("--drift", type=float, default=0.03, help="lighting drift amplitude (gain)")
    p.add_argument(
        "--apron",
        type=float,
        default=0.0,
        help="metres of floor the camera also shows in front of and beyond the bucket, where "
        "missed stones rest (0: the bucket only; 0.08 fits the zones of docs/real-cell/camera)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME[:VALUE]",
        help="inject a fault: drop[:P], delay_ack[:SECONDS], garbage[:P], nak[:P], "
        "overrun[:P], cell_data, freeze, stall (repeatable; default none)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import threading

    from bothrow.cell import rapid
    from bothrow.cell.emulator import Emulator, Faults
    from bothrow.errors import HardwareError

    emu = Emulator(
        args.sim,
        host=args.host,
        port=args.port,
        camera_port=args.camera_port,
        conveyor_port=args.conveyor_port,
        seed=args.seed,
        fps=args.fps,
        object_period=args.object_period,
        move_time=args.move_time,
        noise_std=args.noise,
        drift=args.drift,
        apron=args.apron,
        faults=Faults.parse(args.fault),
        idle_timeout=rapid.IDLE_TIMEOUT if args.idle_timeout is None else args.idle_timeout,
        throw_timeout=rapid.THROW_TIMEOUT if args.throw_timeout is None else args.throw_timeout,
        allow_remote=args.allow_remote,
        protocol=rapid.PROTOCOL_VERSION if args.protocol is None else args.protocol,
    )
    try:
        emu.start()
    except OSError as exc:
        raise HardwareError(
            f"cannot listen on {args.host} ports {args.port}, {args.port + 1}, {args.port + 2} "
            f"(robot, camera, conveyor): {exc}; choose another --port"
        ) from exc
    with emu:
        print(f"robot     {emu.host}:{emu.robot_port}", flush=True)
        print(f"camera    {emu.camera_url}", flush=True)
        print(f"conveyor  {emu.host}:{emu.conveyor_port}", flush=True)
        print(f"cell spec {emu.spec}   (Ctrl-C to stop)", flush=True)
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            pass
    return 0
