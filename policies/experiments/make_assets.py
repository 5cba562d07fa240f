"""Author the committed meshes and the example scene under ``assets/`` (trimesh + MjSpec).

The meshes and how they are made live in :mod:`sim.mujoco.asset_library`; this
script writes them. Re-running it reproduces the committed files exactly (a test
checks it). The folder is built beside ``--out`` and moved into place at the
end, so an interrupted run leaves the old folder whole.

    python scripts/make_assets.py [--out assets]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.io import staged_dir
from sim.mujoco import assets
from sim.mujoco.asset_library import write_assets


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit code (2 for bad input)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=assets.ASSETS_DIR, help="asset folder (default: assets/)")
    args = parser.parse_args(argv)
    try:
        with staged_dir(args.out) as stage:
            write_assets(stage)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    files = [p for p in args.out.rglob("*") if p.is_file()]
    total = sum(p.stat().st_size for p in files)
    print(f"wrote {len(files)} files ({total / 1024:.0f} KB) to {args.out}")
    return 0
