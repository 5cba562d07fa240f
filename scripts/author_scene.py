"""Build a MuJoCo scene from your own meshes: the command line of :mod:`policies.experiments.author_scene` (``--help``).

python scripts/author_scene.py --meshes a.obj b.stl --landmarks 5 --bound 10 --seed 0 --out my_scene
"""

from policies.experiments.author_scene import main

if __name__ == "__main__":
    raise SystemExit(main())
