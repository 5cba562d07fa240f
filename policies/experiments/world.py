"""The world flags the MuJoCo commands share: which objects the landmarks show, and what else is there.

``--objects`` takes library names, mesh files or folders of them (an authored
scene's ``meshes/``), see :mod:`sim.mujoco.catalog`; ``--object-footprint`` scales
the mesh files. ``--distractors N`` adds N objects that are no landmarks
(:mod:`sim.mujoco.distractors`), from ``--distractor-objects`` (default: the
landmarks' catalog), drawn anew at every reset.

``--scene DIR`` runs in a scene ``scripts/author_scene.py`` wrote
(:func:`sim.mujoco.authoring.read_scene`): its objects and distractors and, with
``--scene-layout scene`` (the default), its own landmark layout and headings and
its distractors at their places, the episodes' agent starts and seeds (so their
initial estimates) coming from the episode file's configuration of the scene's
landmark count; with ``--scene-layout episodes`` the episode file's layouts, the
scene's distractors drawn anew at every reset clear of them.

:func:`world_kwargs` turns the flags into the keywords of the MuJoCo environments
(plain values, so shards carry them to any worker), after checking every mesh
once, so a bad input fails before anything runs. Without any of these flags the
keywords are empty and the environments show the library world.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from policies.episodes import EpisodeSet
from policies.experiments import cli
from sim.mujoco import assets
from sim.mujoco.config import SceneConfig

SCENE_LAYOUTS: tuple[str, ...] = ("scene", "episodes")
"""``--scene-layout``: the scene's own landmark layout, or the episode file's."""


def add_world_flags(parser: argparse.ArgumentParser, scene: bool = True, distractors: bool = True) -> None:
    """Add the world flags to a command's parser (``--scene`` and the distractor flags where it supports them)."""
    group = parser.add_argument_group("world (the MuJoCo scene)")
    group.add_argument(
        "--objects",
        nargs="+",
        default=None,
        metavar="PATH",
        help=f"the objects landmarks show, in turn: library names {list(assets.LANDMARK_LIBRARY)}, mesh files "
        "(.obj .stl .ply .glb .gltf .off, metres) or folders of them (default: the library)",
    )
    group.add_argument(
        "--object-footprint",
        type=cli.positive_float,
        default=None,
        metavar="M",
        help="scale every mesh file to this largest planar extent, metres (default: their own sizes)",
    )
    if distractors:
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
    if distractors:
        group.add_argument(
            "--ground",
            default=None,
            help="ground texture: checker (default), flat, noise or an image file (PNG, JPEG)",
        )
        group.add_argument(
            "--calibration",
            type=Path,
            default=None,
            metavar="FILE",
            help="the catalog's own calibration (python -m policies.experiments.variance_calibration "
            "--fidelity P --objects ...; default: the preset's)",
        )
        group.add_argument(
            "--terrain",
            type=cli.non_negative_float,
            default=None,
            metavar="M",
            help="a procedural height-field ground of this amplitude, metres, the objects resting on it "
            "(default: the flat plane)",
        )
    group.add_argument(
        "--scene",
        type=Path,
        default=None,
        metavar="DIR",
        help="run in a scene scripts/author_scene.py wrote: its objects"
        + (", distractors and (--scene-layout scene) layout" if scene else " (the task's own layouts)"),
    )
    if scene:
        group.add_argument(
            "--scene-layout",
            choices=SCENE_LAYOUTS,
            default="scene",
            help="with --scene: its own landmark layout (default; agent starts and seeds from the episode file) "
            "or the episode file's layouts",
        )


def world_kwargs(args: argparse.Namespace, scene: SceneConfig | None = None) -> dict[str, Any]:
    """The MuJoCo env keywords of the world flags, checked (empty without any).

    Sets ``args.authored`` (the :class:`~sim.mujoco.authoring.AuthoredScene` of
    ``--scene`` whose layout the episodes take, else None) and ``args.world_record``
    (what ``world.json`` records).

    Raises:
        ValueError: For a bad catalog or scene folder, or flags that contradict each other.

    """
    from sim.mujoco.authoring import read_scene  # mujoco only where a world is given
    from sim.mujoco.catalog import expand_catalog, resolve_objects
    from sim.mujoco.distractors import DistractorConfig

    kwargs: dict[str, Any] = {}
    objects = getattr(args, "objects", None)
    footprint = getattr(args, "object_footprint", None)
    count = getattr(args, "distractors", 0) or 0
    distractor_objects = getattr(args, "distractor_objects", None)
    folder = getattr(args, "scene", None)
    args.authored = None
    ground = getattr(args, "ground", None)
    calibration = getattr(args, "calibration", None)
    if calibration is not None:
        if not Path(calibration).is_file():
            raise ValueError(f"--calibration {calibration} does not exist")
        kwargs["calibration"] = str(calibration)
    terrain = getattr(args, "terrain", None)
    if terrain:
        from sim.mujoco.terrain import TerrainConfig

        kwargs["terrain"] = TerrainConfig(amplitude=float(terrain))
    if folder is not None:
        given = (objects, footprint, distractor_objects, ground)
        if count or any(v is not None for v in given):
            raise ValueError("--scene brings its own objects, distractors and ground: leave out --objects, --ground, "
                             "--distractors and --distractor-objects")  # fmt: skip
        authored = read_scene(folder)
        resolve_objects(list(authored.objects), None, scene)
        kwargs["objects"] = authored.objects
        if authored.ground != "checker":
            kwargs["ground"] = authored.ground
        if authored.terrain is not None and getattr(args, "scene_layout", None) is not None:
            if "terrain" in kwargs:
                raise ValueError(f"--scene {folder} has its own terrain: leave out --terrain")
            kwargs["terrain"] = authored.terrain
        layout = getattr(args, "scene_layout", None)
        if authored.distractors and layout is not None:
            resolve_objects(list(authored.distractor_objects), None, scene)
            fixed = layout == "scene"  # on the episode file's layouts they are drawn anew, clear of its landmarks
            kwargs["distractors"] = DistractorConfig(
                count=len(authored.distractors),
                objects=authored.distractor_objects,
                positions=authored.distractors if fixed else None,
                yaws=authored.distractor_yaws if fixed else None,
            )
        if layout == "scene":
            kwargs["landmark_yaws"] = authored.yaws
            args.authored = authored
        args.world_record = {"scene": str(folder), "scene_layout": layout, **world_record(kwargs)}
        return kwargs
    if footprint is not None and objects is None:
        raise ValueError("--object-footprint scales the mesh files of --objects: give --objects too")
    if objects is not None:
        entries = [str(e) for e in expand_catalog(objects)]
        resolve_objects(entries, footprint, scene)  # every mesh checked here, before any work
        kwargs["objects"] = tuple(entries)
        if footprint is not None:
            kwargs["object_footprint"] = float(footprint)
    if ground is not None:
        from sim.mujoco.scene import check_ground

        kwargs["ground"] = check_ground(ground)
    if distractor_objects is not None and not count:
        raise ValueError("--distractor-objects is the catalog of --distractors N: give --distractors too")
    if count:
        entries = None
        if distractor_objects is not None:
            entries = tuple(str(e) for e in expand_catalog(distractor_objects))
            resolve_objects(entries, footprint, scene)
        kwargs["distractors"] = DistractorConfig(count=count, objects=entries, footprint=footprint)
    args.world_record = world_record(kwargs)
    return kwargs


def scene_counts(args: argparse.Namespace, counts: list[int] | None) -> list[int] | None:
    """The landmark counts to run: the authored scene's where its layout is used (``--landmarks`` must agree).

    Raises:
        ValueError: For ``--landmarks`` other than the scene's count.

    """
    authored = getattr(args, "authored", None)
    if authored is None:
        return counts
    n = authored.n_landmarks
    if counts and list(dict.fromkeys(counts)) != [n]:
        raise ValueError(f"--scene {args.scene} holds {n} landmarks: leave out --landmarks or give {n}")
    return [n]


def scene_episodes(episode_set: EpisodeSet, args: argparse.Namespace) -> EpisodeSet:
    """``episode_set`` with every episode's landmarks those of the authored scene (where its layout is used).

    Raises:
        ValueError: If the scene's landmarks leave the configuration's area.

    """
    authored = getattr(args, "authored", None)
    if authored is None:
        return episode_set
    landmarks = np.asarray(authored.landmarks, dtype=float)
    if len(landmarks) != episode_set.n_landmarks:
        raise ValueError(f"--scene holds {len(landmarks)} landmarks, the configuration {episode_set.n_landmarks}")
    if np.abs(landmarks).max() > episode_set.bound:
        raise ValueError(
            f"the landmarks of --scene {args.scene} leave the configuration's area [-{episode_set.bound:g}, "
            f"{episode_set.bound:g}]²: author it with --bound {episode_set.bound:g} or use --scene-layout episodes"
        )
    episodes = [{**ep, "landmarks": landmarks.tolist()} for ep in episode_set.episodes]
    return replace(episode_set, episodes=episodes)


def world_record(kwargs: dict[str, Any]) -> dict[str, Any]:
    """The world keywords as JSON types (empty for the library world)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {k: plain(v) for k, v in dataclasses.asdict(value).items()}
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        return value

    return {k: plain(v) for k, v in kwargs.items()}
