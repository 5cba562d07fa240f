"""Build a MuJoCo scene from your own meshes (OBJ, STL, PLY, GLB through trimesh).

Meshes are validated (missing, empty, degenerate, unreadable files and duplicate
names are refused with a clear error), normalized (base at z = 0, planar centre
at the origin, largest footprint ``--footprint`` metres unless ``--keep-scale``)
and placed at random non-overlapping positions or at a layout from an episode
file (the format of ``policies/pretrained/episodes.json``); ``--distractors N`` adds N
objects that are no landmarks (from ``--distractor-meshes``, default the landmark
meshes) at random positions clear of the landmarks. The output folder holds
``scene.xml`` (which includes ``quadrotor.xml``), ``meshes/`` and ``world.json`` (what
``--scene DIR`` of the evaluations reads, :func:`sim.mujoco.authoring.read_scene`); open it with
``python -m mujoco.viewer --mjcf OUT/scene.xml``. Every input is checked before
anything is written, and the folder is built beside ``OUT`` and moved into place
at the end, so an error leaves no partial folder. Errors are one line on stderr,
exit status 2.

    python scripts/author_scene.py --meshes a.obj b.stl --landmarks 5 --bound 10 --seed 0 --out my_scene
    python scripts/author_scene.py --meshes a.obj --layout policies/pretrained/episodes.json --landmarks 5 --out s
    python scripts/author_scene.py --meshes a.obj b.stl --landmarks 5 --distractors 5 --distractor-meshes c.glb --out s
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from policies.episodes import parse_episode_sets
from sim.dynamics import as_points
from sim.io import check_output_location, read_json_file, staged_dir
from sim.mujoco import assets
from sim.mujoco.authoring import check_authored_layout, place_distractors, random_layout, write_scene_files
from sim.mujoco.config import SceneConfig
from sim.mujoco.meshes import load_user_meshes
from sim.mujoco.scene import check_ground, check_layout
from sim.mujoco.terrain import TerrainConfig

DEFAULT_FOOTPRINT = 0.6
"""Largest planar extent user meshes are scaled to, metres (the library's size)."""


def layout_from_file(path: Path, n: int | None, episode: int) -> np.ndarray:
    """Landmark positions from an episode file (as ``policies/pretrained/episodes.json``) or ``{"landmarks": ...}``.

    Raises:
        ValueError: For a missing or malformed file or a missing configuration/episode.

    """
    data = read_json_file(path, "layout file")
    if isinstance(data, dict) and "landmarks" in data and "configs" not in data:
        positions = as_points(data["landmarks"], None, f"layout file {path}: 'landmarks'")
    else:
        sets = parse_episode_sets(data, str(path))
        key = n if n is not None else next(iter(sets))
        if key not in sets:
            raise ValueError(f"layout file {path} has no {key}-landmark configuration (has {sorted(sets)})")
        episodes = sets[key].episodes
        if not 0 <= episode < len(episodes):
            raise ValueError(f"--episode {episode} out of range: {path} has {len(episodes)} episodes")
        positions = np.asarray(episodes[episode]["landmarks"], dtype=float)
    check_layout(positions)
    if n is not None and len(positions) != n:
        raise ValueError(f"layout has {len(positions)} landmarks but --landmarks is {n}")
    return positions


def main(argv: list[str] | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr naming the bad flag or file (nothing written)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", nargs="+", type=Path, required=True, help="mesh files (one object each)")
    parser.add_argument("--landmarks", type=int, default=None, help="number of landmarks (default: one per mesh)")
    parser.add_argument("--bound", type=float, default=10.0, help="random layout half-width, metres")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random layout and headings")
    parser.add_argument("--layout", type=Path, default=None, help="episode file or {'landmarks': ...}")
    parser.add_argument("--episode", type=int, default=0, help="episode index in --layout")
    parser.add_argument("--footprint", type=float, default=DEFAULT_FOOTPRINT, help="scale meshes to this size (m)")
    parser.add_argument("--keep-scale", action="store_true", help="keep the meshes' own scale (metres)")
    parser.add_argument("--distractors", type=int, default=0, help="objects that are no landmarks (default 0)")
    parser.add_argument(
        "--distractor-meshes", nargs="+", type=Path, default=None, help="their meshes (default: --meshes)"
    )
    parser.add_argument(
        "--ground", default="checker", help="ground texture: checker (default), flat, noise or an image file"
    )
    parser.add_argument(
        "--terrain", type=float, default=0.0, help="procedural height-field ground of this amplitude, m (seed: --seed)"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    args = parser.parse_args(argv)
    try:
        check_output_location(args.out)
        if args.landmarks is not None and args.landmarks < 1:
            raise ValueError(f"--landmarks must be >= 1, got {args.landmarks}")
        if not (np.isfinite(args.bound) and args.bound > 0):
            raise ValueError(f"--bound must be > 0, got {args.bound}")
        if args.distractors < 0:
            raise ValueError(f"--distractors must be >= 0, got {args.distractors}")
        if args.distractor_meshes is not None and not args.distractors:
            raise ValueError("--distractor-meshes are the meshes of --distractors N: give --distractors too")
        terrain = TerrainConfig(amplitude=args.terrain, seed=args.seed)
        scale = None if args.keep_scale else args.footprint
        meshes = load_user_meshes(args.meshes, scale)
        distractor_meshes = (
            meshes if args.distractor_meshes is None else load_user_meshes(args.distractor_meshes, scale)
        )
        rng = np.random.default_rng(args.seed)
        if args.layout is not None:
            positions = layout_from_file(args.layout, args.landmarks, args.episode)
        else:
            n = args.landmarks or len(meshes)
            footprints = [meshes[j % len(meshes)].footprint for j in range(n)]
            positions = random_layout(rng, n, args.bound, footprints)
        yaws = rng.uniform(0, 2 * np.pi, len(positions))
        footprints = [meshes[j % len(meshes)].footprint for j in range(len(positions))]
        check_authored_layout(positions, footprints, SceneConfig().ground_half_size)
        k = args.distractors
        radii = [0.5 * distractor_meshes[i % len(distractor_meshes)].footprint for i in range(k)]
        distractors = place_distractors(rng, k, args.bound, positions, [0.5 * f for f in footprints], radii)
        distractor_yaws = rng.uniform(0, 2 * np.pi, k)
        with staged_dir(args.out) as stage:
            write_scene_files(stage, meshes, positions, yaws, distractor_meshes=distractor_meshes[:k] if k else (),
                              distractor_positions=distractors, distractor_yaws=distractor_yaws,
                              ground=check_ground(args.ground), terrain=terrain)  # fmt: skip
        scene = args.out / assets.SCENE_FILE
    except (ValueError, OSError) as exc:
        message = " ".join(str(exc).split())  # one line, whatever the cause (MuJoCo's errors span lines)
        print(f"error: {message}", file=sys.stderr)
        return 2
    for info in meshes:
        note = "" if info.watertight else "  (not watertight: shell inertia)"
        print(f"  {info.name}: footprint {info.footprint:.2f} m, height {info.height:.2f} m{note}")
    extra = f" and {args.distractors} distractors" if args.distractors else ""
    print(f"wrote {scene} with {len(positions)} landmarks{extra}; view: python -m mujoco.viewer --mjcf {scene}")
    return 0
