"""Author the committed meshes and the example scene under ``assets/`` (trimesh + MjSpec).

The command line of :mod:`policies.experiments.make_assets`; ``--help`` lists the flags.
"""

from policies.experiments.make_assets import main

if __name__ == "__main__":
    raise SystemExit(main())
