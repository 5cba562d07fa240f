"""Build a MuJoCo scene from your own meshes (OBJ, STL, PLY, GLB through trimesh).

Meshes are validated (missing, empty, degenerate, unreadable files and duplicate
names are refused with a clear error), normalized (base at z = 0, planar centre
at the origin, largest footprint ``--footprint`` metres unless ``--keep-scale``)
and placed at random non-overlapping positions or at a layout from an episode
file (the format of ``policies/pretrained/episodes.json``). The output folder holds ``scene.xml`` (which includes
``quadrotor.xml``) and ``meshes/``; open it with
``python -m mujoco.viewer --mjcf OUT/scene.xml``. Every input is checked before
anything is written, and the folder is built beside ``OUT`` and moved into place
at the end, so an error leaves no partial folder. Errors are one line on stderr,
exit status 2.

    python scripts/author_scene.py --meshes a.obj b.stl --landmarks 5 --bound 10 --seed 0 --out my_scene
    python scripts/author_scene.py --meshes a.obj --layout policies/pretrained/episodes.json --landmarks 5 --out s

The command line of :mod:`sim.mujoco.author_scene`.
"""

from sim.mujoco.author_scene import main

if __name__ == "__main__":
    raise SystemExit(main())
