"""TransDexData-style dataset builder (the paper's section IV): human hand crops from videos or image
folders, Shadow joint labels from teleopd's position-mode retargeting, and nine rendered views of the
Shadow hand at each label. Format and choices: docs/DATASET.md. Entry point: ``python -m
transdexnet.dataset.build``.
"""

import os

# MuJoCo picks its OpenGL backend when it is first imported: headless EGL (Mesa's llvmpipe without a
# GPU) unless the caller chose one (MUJOCO_GL=osmesa needs Debian's libosmesa6).
os.environ.setdefault("MUJOCO_GL", "egl")

BUILDER_VERSION = "1"
