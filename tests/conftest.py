import os

# Headless rendering everywhere in the tests; users may override.
os.environ.setdefault("MUJOCO_GL", "egl")
