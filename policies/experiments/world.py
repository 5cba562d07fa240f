"""The world flags the MuJoCo commands share: which objects the landmarks show, and what else is there.

``--objects`` takes library names, mesh files or folders of them (an authored
scene's ``meshes/``), see :mod:`sim.mujoco.catalog`; ``--object-footprint`` scales
the mesh files. ``--distractors N`` adds N objects that are no landmarks
(:mod:`sim.mujoco.distractors`), from ``--distractor-objects`` (default: the
landmarks' catalog), drawn anew at every reset. :func:`world_kwargs` turns the flags into the keywords of the MuJoCo
environments (plain strings and numbers, so shards carry them to any worker), after
checking the catalog once, so a bad mesh fails before anything runs. Without any of
these flags the keywords are empty and the environments are exactly today's.
"""

from __future__ import annotations

import argparse
import dataclasses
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
    group.add_argument(
        "--distractors",
        type=cli.non_negative_int,
        default=0,
        metavar="N",
        help="objects that are no landmarks, placed anew at every reset clear of the landmarks (default 0)",
    )
    group.add_argument(
        "--distractor-objects",
        nargs="+",
        default=None,
        metavar="PATH",
        help="the distractors' catalog, as --objects (default: the landmarks' catalog)",
    )


def world_kwargs(args: argparse.Namespace, scene: SceneConfig | None = None) -> dict[str, Any]:
    """The MuJoCo env keywords of the world flags, checked (empty without any).

    Raises:
        ValueError: For a bad catalog (see :func:`sim.mujoco.catalog.resolve_objects`).

    """
    from sim.mujoco.catalog import expand_catalog, resolve_objects  # mujoco only where a world is given
    from sim.mujoco.distractors import DistractorConfig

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
    count = getattr(args, "distractors", 0) or 0
    distractor_objects = getattr(args, "distractor_objects", None)
    if distractor_objects is not None and not count:
        raise ValueError("--distractor-objects is the catalog of --distractors N: give --distractors too")
    if count:
        entries = None
        if distractor_objects is not None:
            entries = tuple(str(e) for e in expand_catalog(distractor_objects))
            resolve_objects(entries, footprint, scene)
        kwargs["distractors"] = DistractorConfig(count=count, objects=entries, footprint=footprint)
    return kwargs


def world_record(kwargs: dict[str, Any]) -> dict[str, Any]:
    """What a results file records of the world (JSON types; empty for the library world)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {k: plain(v) for k, v in dataclasses.asdict(value).items()}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        return value

    return {k: plain(v) for k, v in kwargs.items()}
