"""TransDexData-style dataset builder (the paper's section IV): human hand crops from videos or image
folders, Shadow joint labels from teleopd's position-mode retargeting, and nine rendered views of the
Shadow hand at each label. Format and choices: docs/DATASET.md. Entry point: ``python -m
transdexnet.dataset.build``.
"""

BUILDER_VERSION = "1"
