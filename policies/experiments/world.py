"""The world flags the MuJoCo commands share: which objects the landmarks show.

``--objects`` takes library names, mesh files or folders of them (an authored
scene's ``meshes/``), see :mod:`sim.mujoco.catalog`; ``--object-footprint`` scales
the mesh files. :func:`world_kwargs` turns the flags into the keywords of the MuJoCo
environments (plain strings and numbers, so shards carry them to any worker), after
checking the catalog once, so a bad mesh fails before anything runs. Without any of
these flags the keywords are empty and the environments are exactly today's.
"""

from __future__ import annotations

import argparse
from typing import Any

from policies.experiments import cli
from sim.mujoco import assets as A
from sim.mujoco.config import SceneConfig


def add_world_flags(parser: argparse.ArgumentParser) -> None:
    """Add ``--objects`` and ``--object-footprint`` to a command's parser."""
    group = parser.add_argument_group("world (the MuJoCo scene)")
    group.add_argument(
        "--objects",
        nargs="+",
        default=None,
        metavar="PATH",
        help=f"the objects landmarks show, in turn: library names {list(A.LANDMARK_LIBRARY)}, mesh files "
        "(.obj .stl .ply .glb .gltf .off, metres) or folders of them (default: the library)",
    )
    group.add_argument(
        "--object-footprint",
        type=cli.positive_float,
        default=None,
        metavar="M",
        help="scale every mesh file to this largest planar extent, metres (default: their own sizes)",
    )


def world_kwargs(args: argparse.Namespace, scene: SceneConfig | None = None) -> dict[str, Any]:
    """The MuJoCo env keywords of the world flags, checked (empty without any).

    Raises:
        ValueError: For a bad catalog (see :func:`sim.mujoco.catalog.resolve_objects`).

    """
    from sim.mujoco.catalog import expand_catalog, resolve_objects  # mujoco only where a world is given

    kwargs: dict[str, Any] = {}
    objects = getattr(args, "objects", None)
    footprint = getattr(args, "object_footprint", None)
    if footprint is not None and objects is None:
        raise ValueError("--object-footprint scales the mesh files of --objects: give --objects too")
    if objects is not None:
        entries = [str(e) for e in expand_catalog(objects)]
        resolve_objects(entries, footprint, scene)  # every mesh checked here, before any work
        kwargs["objects"] = tuple(entries)
        if footprint is not None:
            kwargs["object_footprint"] = float(footprint)
    return kwargs


def world_record(kwargs: dict[str, Any]) -> dict[str, Any]:
    """What a results file records of the world (JSON types; empty for the library world)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}
