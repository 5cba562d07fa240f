"""Render a labelled RGB-D dataset of an authored scene (``scripts/render_dataset.py``).

Frame i looks down from the flight altitude at a position drawn uniformly over the
scene's objects (their bounding square, 1 m beyond) with a uniform heading, from a
generator seeded with ``(--seed, i)``, so every frame is the same whoever renders it
and in whatever order. The frames go in chunks of ``--chunk`` (BOP's scene folders)::

    dataset.json                      what the frames are of: scene, size, seed, preset, formats
    CHUNK/rgb/FRAME.png               RGB, 8 bit (FRAME: the frame's index, 6 digits)
    CHUNK/depth/FRAME.png             depth along the optical axis, 16-bit millimetres (0: no depth)
    CHUNK/mask/FRAME.png              instance ids, 16 bit: 0 background, k the object of mask_id k
    CHUNK/scene_camera.json           per frame: cam_K, depth_scale, cam_R_w2c, cam_t_w2c, size
    CHUNK/scene_gt.json               per frame, per object: obj_name, kind, mask_id, cam_R_m2c, cam_t_m2c
    CHUNK/scene_gt_info.json          per frame, per object: mask_id, px_count_visib

The conventions are the BOP format's: ``cam_K`` 3×3 row-major in pixels,
``depth_scale`` (a depth PNG value × scale = millimetres), rotations row-major,
translations in millimetres, OpenCV camera axes (x right, y down, z forward),
``*_m2c`` model to camera, ``*_w2c`` world to camera. Where it differs: objects are
named by their mesh stem (``obj_name``; the meshes are the scene's ``meshes/``, in
metres, base at z = 0) instead of integer ids, with ``kind`` landmark | distractor;
one instance-id PNG per frame instead of one mask per object; and the world pose
(``world_t`` m, ``world_yaw`` rad, ``camera_world``, ``camera_yaw``) is added.

``--fidelity`` adds the preset's stereo depth noise and invalid pixels and its camera
read noise (default ``ideal``: exact images). ``--along-policy MODEL`` takes the views
along a policy's flights in the scene instead (:func:`policy_views`, nadir, heading 0);
``--float-depth`` adds ``CHUNK/depth_m/FRAME.npy``, float32 metres. Each chunk is built aside and moved into
place whole (:func:`sim.io.staged_dir`) under the folder's lock (one writer), so a
killed run loses at most the chunk it was in, and the same command resumes it.
A chunk's images are encoded and written by a small thread pool while the next frames
render (OpenCV releases the GIL; still one process). ``--bench`` measures frames per
second (render, encode, write) at 100 × 100 and 640 × 480 and merges them into
``outputs/bench.json``.

    python scripts/render_dataset.py --scene my_scene --frames 1000 --out outputs/dataset
    python scripts/render_dataset.py --scene my_scene --frames 1000 --size 640 480 --fidelity realistic --out d
    python scripts/render_dataset.py --bench
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

import sim.mujoco  # noqa: F401  (selects the OpenGL backend before anything imports mujoco)
from policies.experiments import cli
from sim.io import atomic_write_json, folder_lock, read_json_file, staged_dir
from sim.mujoco.asset_library import write_assets
from sim.mujoco.authoring import AuthoredScene, read_scene
from sim.mujoco.dataset import DatasetRenderer, depth_png
from sim.mujoco.fidelity import PRESETS

FORMAT_VERSION = 1
"""``version`` of ``dataset.json``."""
LOCK_FILE = ".render_dataset.lock"
"""The folder's lock file (one writer)."""
BENCH_SIZES: tuple[tuple[int, int], ...] = ((100, 100), (640, 480))
"""Image sizes ``--bench`` measures."""
BENCH_FRAMES = 200
"""Frames per size ``--bench`` renders."""
IMAGE_FOLDERS = ("rgb", "depth", "mask")
"""The image folders of a chunk."""
CHUNK = 100
"""Frames per chunk folder (a BOP scene folder; the unit a killed run loses at most)."""
ENCODE_THREADS = 2
"""Threads that encode and write a chunk's images while the next frames render (OpenCV releases the GIL)."""
PENDING_FRAMES = 8
"""Frames rendered ahead of their writes at most (bounds the images held in memory)."""


def write_png(path: Path, image: np.ndarray) -> None:
    """An RGB (H, W, 3) uint8 or single-channel uint16 image as a PNG (inside a staged chunk folder).

    Raises:
        OSError: If OpenCV cannot write it.

    """
    pixels = image[..., ::-1] if image.ndim == 3 else image
    if not cv2.imwrite(str(path), np.ascontiguousarray(pixels)):
        raise OSError(f"cannot write {path}")


def policy_views(scene: AuthoredScene, model: Path, frames: int, seed: int) -> np.ndarray:
    """Camera positions (frames, 2) along a policy's flights in the scene, episode after episode.

    Episode e is the scene's layout (its objects, headings and distractors) from the
    start and initial estimates of seed ``seed + e``, sensed at ``ideal``; the positions
    are where the policy took the drone, its start included.

    Raises:
        ValueError: For a checkpoint that does not load for the scene's landmark count.

    """
    from policies.checkpoints import load_policy
    from sim.config import TaskConfig
    from sim.mujoco.distractors import DistractorConfig
    from sim.mujoco.env import LandmarkLocalizationMuJoCoEnv

    landmarks = np.asarray(scene.landmarks, dtype=float)
    # The task's area must hold the scene's landmarks; the preset's where it does.
    bound = max(float(np.ceil(np.abs(landmarks).max())), TaskConfig.preset(scene.n_landmarks).bound)
    distractors = DistractorConfig(len(scene.distractors), scene.distractor_objects or None,
                                   scene.distractors or None, scene.distractor_yaws or None)  # fmt: skip
    env = LandmarkLocalizationMuJoCoEnv(n_landmarks=scene.n_landmarks, bound=bound, objects=list(scene.objects),
                                        landmark_yaws=scene.yaws, distractors=distractors, ground=scene.ground,
                                        terrain=scene.terrain, fidelity="ideal")  # fmt: skip
    try:
        policy = load_policy(model, env.observation_space)
        views: list[np.ndarray] = []
        episode = 0
        while len(views) < frames:
            obs, _ = env.reset(seed=seed + episode, options={"landmarks": landmarks.tolist()})
            views.append(env.agent.copy())
            done = False
            while not done and len(views) < frames:
                obs, _, terminated, truncated, _ = env.step(policy.predict(obs, deterministic=True)[0])
                views.append(env.agent.copy())
                done = terminated or truncated
            episode += 1
    finally:
        env.close()
    return np.array(views[:frames])


def chunk_name(chunk: int) -> str:
    """Folder name of chunk ``chunk`` (a BOP scene folder)."""
    return f"{chunk:06d}"


def render_chunk(
    out: Path,
    name: str,
    renderer: DatasetRenderer,
    seed: int,
    frames: range,
    bar: Any = None,
    float_depth: bool = False,
) -> None:
    """Render ``frames`` into the chunk folder ``out/name``, built aside and moved into place whole.

    ``float_depth`` adds ``depth_m/FRAME.npy``, the depth in metres as float32 (NaN or
    inf where there is none).

    Its files are plain writes inside the staging folder (one rename makes the chunk
    appear, complete), so a killed run leaves no partial chunk.
    """
    camera, gt, info = {}, {}, {}
    with staged_dir(out / name) as stage, ThreadPoolExecutor(ENCODE_THREADS) as pool:
        for sub in IMAGE_FOLDERS + (("depth_m",) if float_depth else ()):
            (stage / sub).mkdir()
        pending: deque[Future] = deque()
        for i in frames:
            rgb, depth, mask, record = renderer.render(seed, i)
            while len(pending) >= PENDING_FRAMES:
                pending.popleft().result()
            pending.append(pool.submit(write_frame, stage, f"{i:06d}", rgb, depth, mask, float_depth))
            objects = record.pop("objects")
            camera[str(i)] = record
            gt[str(i)] = [{k: v for k, v in o.items() if k != "px_count_visib"} for o in objects]
            info[str(i)] = [{"mask_id": o["mask_id"], "px_count_visib": o["px_count_visib"]} for o in objects]
            if bar is not None:
                bar.update(1)
        while pending:  # every image is on disk (or its error raised) before the chunk is moved into place
            pending.popleft().result()
        for file, doc in (("scene_camera.json", camera), ("scene_gt.json", gt), ("scene_gt_info.json", info)):
            (stage / file).write_text(json.dumps(doc))  # compact: the C encoder


def write_frame(stage: Path, key: str, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, float_depth: bool) -> None:
    """Encode and write one frame's images into the staged chunk folder ``stage``."""
    write_png(stage / "rgb" / f"{key}.png", rgb)
    write_png(stage / "depth" / f"{key}.png", depth_png(depth))
    if float_depth:
        np.save(stage / "depth_m" / f"{key}.npy", np.asarray(depth, dtype=np.float32))
    write_png(stage / "mask" / f"{key}.png", mask)


def describe(args: argparse.Namespace, scene: AuthoredScene) -> dict[str, Any]:
    """``dataset.json``: what the frames are of (a resumed run must match it)."""
    return {
        "version": FORMAT_VERSION,
        "scene": str(Path(args.scene).resolve()),
        "size": list(args.size),
        "seed": args.seed,
        "fidelity": args.fidelity,
        "chunk": args.chunk,
        "along_policy": None if args.along_policy is None else str(Path(args.along_policy).resolve()),
        "float_depth": bool(args.float_depth),
        "objects": [Path(p).name for p in scene.objects],
        "distractors": len(scene.distractors),
        "layout": "CHUNK/{rgb,depth,mask}/FRAME.png, CHUNK/scene_camera.json, scene_gt.json, scene_gt_info.json",
        "depth": "16-bit PNG, millimetres along the optical axis (x depth_scale), 0 = no depth",
        "mask": "16-bit PNG, 0 = background, k = the object of mask_id k in scene_gt.json",
    }


def render_dataset(args: argparse.Namespace, progress: bool = True, executor: cli.Executor = cli.serial_map) -> int:
    """Render the missing chunks of ``args.out`` (see the module docstring); returns the frames rendered.

    The chunks are :class:`ChunkShard` s mapped with ``executor`` (in this process by
    default; ``--workers N`` on Ray), each written by whichever process renders it.

    Raises:
        ValueError: For a bad scene folder or a folder that holds another dataset.
        FolderBusy: If another process is writing the folder.

    """
    scene = read_scene(args.scene)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder")
    meta = describe(args, scene)
    manifest = out / "dataset.json"
    if manifest.is_file():
        old = read_json_file(manifest, "dataset manifest")
        if old != meta:
            differs = sorted(k for k in meta if old.get(k) != meta[k]) if isinstance(old, dict) else ["everything"]
            raise ValueError(
                f"{out} holds another dataset (differs in {', '.join(differs)}): give another --out, "
                "or the same flags to resume it"
            )
    elif out.is_dir() and any(out.iterdir()):
        raise ValueError(f"--out {out} holds other files and no dataset.json: give an empty or new folder")
    chunks = [range(s, min(s + args.chunk, args.frames)) for s in range(0, args.frames, args.chunk)]
    todo = []
    for c, frames in enumerate(chunks):
        camera = out / chunk_name(c) / "scene_camera.json"
        # A chunk of a run with fewer frames is shorter than it should be: rendered again, whole.
        if not (camera.is_file() and len(read_json_file(camera, "chunk file")) == len(frames)):
            todo.append((chunk_name(c), frames))
    if not todo:
        return 0
    out.mkdir(parents=True, exist_ok=True)
    views = None
    if args.along_policy is not None:
        views = policy_views(scene, Path(args.along_policy), args.frames, args.seed)

    def own_views(frames: range) -> tuple | None:
        return None if views is None else tuple(map(tuple, views[frames.start : frames.stop].tolist()))

    shards = [
        ChunkShard(str(args.scene), str(out), name, frames, args.seed, tuple(args.size), args.fidelity,
                   bool(args.float_depth), own_views(frames))
        for name, frames in todo
    ]  # fmt: skip
    total = sum(len(r) for _, r in todo)
    try:
        with folder_lock(out / LOCK_FILE, out, "dataset folder"):
            atomic_write_json(manifest, meta)
            with tqdm(total=total, desc="frames", unit="frame", disable=not progress) as bar:
                if executor is cli.serial_map:
                    for shard in shards:  # the bar moves with every frame
                        render_shard(shard, bar)
                else:
                    for count in executor(render_shard, shards):
                        bar.update(count)
    finally:
        close_renderers()
    return total


@dataclass(frozen=True)
class ChunkShard:
    """One chunk of a dataset, self-contained for a worker process.

    Attributes:
        scene: The scene folder.
        out: The dataset folder.
        name: The chunk's folder name.
        frames: Its frame indices.
        seed: The views' seed.
        size: Image (width, height), pixels.
        fidelity: The noise preset.
        float_depth: Whether to write float32 depth too.
        views: Fixed camera positions of its frames ((x, y), ...), metres; None: drawn.

    """

    scene: str
    out: str
    name: str
    frames: range
    seed: int
    size: tuple[int, int]
    fidelity: str
    float_depth: bool = False
    views: tuple[tuple[float, float], ...] | None = None


_RENDERERS: dict[tuple, DatasetRenderer] = {}
"""This process's renderers, by (scene, size, fidelity): a worker builds each scene once."""


def render_shard(shard: ChunkShard, bar: Any = None) -> int:
    """Render one chunk in this process (its renderer built once per process); returns its frame count."""
    key = (shard.scene, shard.size, shard.fidelity)
    if key not in _RENDERERS:
        _RENDERERS[key] = DatasetRenderer(read_scene(shard.scene), *shard.size, shard.fidelity)
    renderer = _RENDERERS[key]
    renderer.views = None
    if shard.views is not None:
        # Frame i of the chunk is seen from its own position: views indexed by frame.
        renderer.views = np.zeros((shard.frames.stop, 2))
        renderer.views[shard.frames.start : shard.frames.stop] = np.asarray(shard.views, dtype=float)
    render_chunk(Path(shard.out), shard.name, renderer, shard.seed, shard.frames, bar, shard.float_depth)
    return len(shard.frames)


def close_renderers() -> None:
    """Free this process's renderers (their GL contexts)."""
    while _RENDERERS:
        _RENDERERS.popitem()[1].close()


def bench(sizes: Sequence[tuple[int, int]] = BENCH_SIZES, frames: int = BENCH_FRAMES) -> dict[str, float]:
    """Frames per second of the export (render RGB + depth + segmentation, encode, write) on the example scene."""
    figures = {}
    with tempfile.TemporaryDirectory() as folder:
        assets = Path(folder) / "scene"
        write_assets(assets)
        scene = read_scene(assets)
        for w, h in sizes:
            renderer = DatasetRenderer(scene, w, h)
            try:
                render_chunk(Path(folder), f"warm_{w}x{h}", renderer, 0, range(2))  # contexts, buffers, caches
                start = time.perf_counter()
                render_chunk(Path(folder), f"out_{w}x{h}", renderer, 0, range(frames))
                figures[f"{w}x{h}"] = round(frames / (time.perf_counter() - start), 1)
            finally:
                renderer.close()
    return figures


def merge_bench(path: Path, figures: dict[str, float]) -> None:
    """Put the dataset figures under ``dataset_frames_per_s`` of the benchmark file ``path`` (created if missing)."""
    doc = read_json_file(path, "benchmark file") if path.is_file() else {}
    if not isinstance(doc, dict):
        raise ValueError(f"benchmark file {path} is not a JSON object")
    doc["dataset_frames_per_s"] = figures
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, doc)


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = cli.Parser(prog="render_dataset.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", type=Path, help="the scene folder scripts/author_scene.py wrote")
    p.add_argument("--frames", type=cli.positive_int, default=100, help="frames in the dataset (default 100)")
    p.add_argument("--size", type=cli.positive_int, nargs=2, default=[100, 100], metavar=("W", "H"),
                   help="image size, pixels (default 100 100, the environment's camera)")  # fmt: skip
    p.add_argument("--seed", type=cli.non_negative_int, default=0, help="seed of the views")
    p.add_argument("--chunk", type=cli.positive_int, default=CHUNK, help=f"frames per chunk folder (default {CHUNK})")
    p.add_argument("--fidelity", choices=PRESETS, default="ideal", help="noise of this preset (default ideal: none)")
    p.add_argument(
        "--along-policy",
        type=Path,
        default=None,
        metavar="MODEL",
        help="views along the flights of this SB3 checkpoint in the scene (default: drawn over it)",
    )
    p.add_argument("--float-depth", action="store_true", help="also write depth_m/FRAME.npy (float32 metres)")
    p.add_argument("--out", type=Path, help="dataset folder (filled in place; the same command resumes it)")
    p.add_argument("--bench", action="store_true", help="measure frames/s, merge them into --bench-file")
    p.add_argument("--bench-file", type=Path, default=Path("outputs/bench.json"), help="(default outputs/bench.json)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None, backend: cli.Backend | None = None) -> int:
    """The command line: exit 0, or 2 with one line on stderr naming the bad flag or input.

    Args:
        argv: The arguments (default: ``sys.argv[1:]``).
        backend: Where the chunks render (default: the installed backend, :func:`cli.installed_backend`;
            in this process without ``--workers`` / ``--address``).

    """
    try:
        backend = cli.backend_or_installed(backend)
        args = cli.parse_args(build_parser(), argv, backend)
        if args.bench:
            figures = bench()
            merge_bench(args.bench_file, figures)
            print(f"dataset export frames/s (one process): {json.dumps(figures)} -> {args.bench_file}")
            return 0
        if args.scene is None or args.out is None:
            raise ValueError("give --scene DIR and --out DIR (or --bench)")
        with cli.executor_of(backend, args) as executor:
            done = render_dataset(args, progress=not args.no_progress, executor=executor)
    except (ValueError, OSError) as exc:
        return cli.fail(exc)
    print(f"rendered {done} frames into {args.out} ({args.frames} in all)", file=sys.stdout)
    return 0
