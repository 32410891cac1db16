"""Find cells by name: simulators through the ``bothrow.cells`` entry-point group.

bothrow never imports the simulators: a distribution registers them, e.g.::

    [project.entry-points."bothrow.cells"]
    rim = "sims.rim:RimCell"

so a third party can add a world without touching bothrow.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from bothrow.errors import InvalidInput

__all__ = ["available_sims", "load_sim", "open_cell"]


def available_sims() -> list[str]:
    """Names of the registered simulators."""
    from importlib.metadata import entry_points  # slow to import: only when cells are looked up

    return sorted(ep.name for ep in entry_points(group="bothrow.cells"))


def load_sim(name: str) -> Any:
    """The simulator class (or factory) registered as ``name``.

    Raises:
        InvalidInput: If no simulator has that name.
    """
    from importlib.metadata import entry_points

    for ep in entry_points(group="bothrow.cells"):
        if ep.name == name:
            return ep.load()
    raise InvalidInput(f"unknown simulator {name!r}; registered: {', '.join(available_sims())}")


def open_cell(spec: str, seed: int | None = None, **options: Any) -> Any:
    """Open a cell from a spec string.

    Args:
        spec: ``sim:NAME`` for a registered simulator (``sim:projectile``, ``sim:rim``),
            optionally with options of its constructor, ``sim:NAME:KEY=VALUE,...``
            (``sim:projectile:drift=step-delay@1000``; numbers are read as int, then float);
            ``emulator:HOST:PORT`` for a :class:`~bothrow.cell.real.RealCell` wired to a
            running ``bothrow emulate`` (robot on ``PORT``, camera on ``PORT + 1``, conveyor on
            ``PORT + 2``); ``abb:HOST:PORT`` for the real cell (robot at ``HOST:PORT``; the
            options ``camera`` (device index, file or URL), ``conveyor`` (a feed spec, see
            :func:`~bothrow.cell.conveyor.open_conveyor`) and ``detector`` (a calibration file
            from ``bothrow camera calibrate``) are required).
        seed: Seed for a simulator (a real or emulated cell has no seed and ignores it).
        **options: For ``sim:``, passed to the cell's constructor. For ``emulator:`` and
            ``abb:``: ``space``, ``camera``, ``conveyor``, ``detector`` (a
            :class:`~bothrow.cell.camera.DetectorConfig` or a path), ``camera_port``,
            ``conveyor_port``, ``robot`` (keyword arguments of
            :class:`~bothrow.cell.robot.AbbRobot`) and those of
            :class:`~bothrow.cell.real.RealCell` (``settle``, ``evidence_dir``, ...).

    Raises:
        InvalidInput: For a malformed spec, an unknown name or missing options.
        HardwareError: If a part of a real or emulated cell cannot be reached.
    """
    kind, _, rest = spec.partition(":")
    if kind == "sim" and rest:
        from bothrow.presets import parse_spec

        name, spec_options = parse_spec(rest)
        factory = load_sim(name)
        kwargs = {**spec_options, **options}
        try:
            inspect.signature(factory).bind(seed=seed, **kwargs)
        except TypeError as exc:
            raise InvalidInput(f"cell spec {spec!r}: {exc}") from None
        return factory(seed=seed, **kwargs)
    if kind in ("emulator", "abb"):
        host, _, port = rest.rpartition(":")
        # An IPv6 host may come bracketed, as in a URL: emulator:[::1]:7000.
        host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
        if host and port.isdigit() and 0 < int(port) < 65536:
            return _open_real(kind, host, int(port), options)
    raise InvalidInput(
        f"cell spec {spec!r} is not one of sim:NAME ({', '.join(available_sims())}), "
        "emulator:HOST:PORT, abb:HOST:PORT"
    )


def _open_real(kind: str, host: str, port: int, options: dict[str, Any]) -> Any:
    from bothrow.cell.camera import BucketCamera, BucketDetector, DetectorConfig, calibrate
    from bothrow.cell.conveyor import TcpConveyor, open_conveyor
    from bothrow.cell.real import RealCell
    from bothrow.cell.robot import AbbRobot
    from bothrow.space import paper_space

    opts = dict(options)
    space = opts.pop("space", None) or paper_space()
    camera_src = opts.pop("camera", None)
    conveyor_spec = opts.pop("conveyor", None)
    detector = opts.pop("detector", None)
    camera_port = opts.pop("camera_port", port + 1)
    conveyor_port = opts.pop("conveyor_port", port + 2)
    robot_kw = opts.pop("robot", {})
    if kind == "abb":
        missing = [
            n
            for n, v in (
                ("camera", camera_src),
                ("conveyor", conveyor_spec),
                ("detector", detector),
            )
            if v is None
        ]
        if missing:
            raise InvalidInput(f"abb:{host}:{port} needs the options {', '.join(missing)}")
    if camera_src is None:
        url_host = f"[{host}]" if ":" in host else host
        camera_src = f"http://{url_host}:{camera_port}/bucket.mjpg"
    robot = AbbRobot(host, port, space, **robot_kw)
    robot.connect()
    parts: list[Any] = [robot]
    try:
        camera = BucketCamera(camera_src)
        parts.append(camera)
        if conveyor_spec is None:
            conveyor: Any = TcpConveyor(host, conveyor_port, space.context)
        else:
            conveyor = open_conveyor(conveyor_spec, space.context)
        parts.append(conveyor)
        if isinstance(detector, (str, Path)):
            detector = DetectorConfig.load(detector)
        if detector is None:  # the emulator's bucket: calibrate on its static frames
            detector = calibrate(camera.frames(6))
        return RealCell(robot, camera, conveyor, BucketDetector(detector), space=space, **opts)
    except BaseException:
        for p in parts:
            p.close()
        raise
