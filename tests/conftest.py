"""Test-wide settings: headless MuJoCo, single-threaded torch (xdist runs two workers)."""

import os

os.environ.setdefault("MUJOCO_GL", "disable")
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

torch.set_num_threads(1)
