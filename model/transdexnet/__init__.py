"""TransDexNet for teleopd: one RGB image of a human hand -> the 22 Shadow hand joint angles.

Model (model.py), losses (losses.py), dataset reader (data.py), training (train.py), ONNX export
(export.py) and the paper's evaluation (metrics.py, evaluate.py). See docs/TRANSDEXNET.md.
"""

__version__ = "0.1.0"
