"""Train and export the committed pretrained policies (resumable; skips finished ones).

Each model is trained by ``scripts/train.py`` with the committed defaults into
``runs/<name>/n<N>/seed<S>`` and its best model is exported, without optimizer
state, with its manifest to ``policies/pretrained/<name>/n<N>/seed<S>/``.

Usage:
    python scripts/train_pretrained.py --groups ppo-att ppo-mlp [--landmarks 3 5 8] [--seeds 0 10 100]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from policies.evaluation import PRETRAINED_DIR, SEEDS, checkpoint_path
from policies.training import export_policy

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train as train_script  # noqa: E402

GROUPS: dict[str, list[str]] = {
    "ppo-att": ["--model", "ppo-att"],
    "ppo-mlp": ["--model", "ppo-mlp"],
    "ppo-att-square": ["--model", "ppo-att", "--fov-shape", "square", "--fov-size", "2.0"],
    "ppo-att-noise": ["--model", "ppo-att", "--motion-noise", "0.2"],
    "ppo-mlp-noise": ["--model", "ppo-mlp", "--motion-noise", "0.2"],
    "ppo-att-mixed": ["--model", "ppo-att"],
    "ppo-att-prior": ["--model", "ppo-att", "--high-info-prob", "0.5"],
}
"""Pretrained model families: folder name -> ``scripts/train.py`` flags."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--groups", nargs="+", choices=sorted(GROUPS), default=["ppo-att", "ppo-mlp"])
    p.add_argument("--landmarks", type=int, nargs="+", default=[3, 5, 8])
    p.add_argument(
        "--mixed-counts",
        type=int,
        nargs="+",
        default=[3, 4, 5, 6, 7, 8],
        help="landmark counts of the ppo-att-mixed family (one model serves them all)",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch threads per training (the committed models: 1 each, two queues side by side)",
    )
    args = p.parse_args(argv)
    for group in args.groups:
        mixed = group.endswith("-mixed")
        counts = ["-".join(map(str, sorted(args.mixed_counts)))] if mixed else args.landmarks
        for n in counts:
            for seed in args.seeds:
                dest = checkpoint_path(group, n, seed, PRETRAINED_DIR)
                if dest.is_file() and dest.with_name("manifest.json").is_file():
                    print(f"{dest} exists; skipping")
                    continue
                out = args.runs / group / f"n{n}" / f"seed{seed}"
                landmarks = str(n).split("-")
                flags = [
                    *GROUPS[group],
                    "--landmarks",
                    *landmarks,
                    "--seed",
                    str(seed),
                    "--out",
                    str(out),
                    "--no-progress",
                ]
                code = train_script.main(flags)
                if code:
                    return code
                export_policy(out / "model.zip", dest)
                manifest = json.loads((out / "manifest.json").read_text())
                manifest["exported_from"] = str(out / "model.zip")
                dest.with_name("manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
                shutil.copy(out / "train_state.json", dest.with_name("train_state.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
