"""The paper's losses, eq. 3-8.

joint (eq. 3, 4): MSE of each branch's prediction against the ground-truth joints;
consistency (eq. 5): MSE between the two branches' latent features;
physical (eq. 6, 7): mean over the joints of the hinge distance outside [lower, upper];
total (eq. 8): their weighted sum, every weight 1 by default as in the paper.
Every term is averaged over the batch as well.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from .spec import JointTable


def joint_loss(pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Eq. 3/4: (1/N) sum_i (pred_i - truth_i)^2, averaged over the batch."""
    return ((pred - truth) ** 2).mean()


def consistency_loss(feature_human: torch.Tensor, feature_robot: torch.Tensor) -> torch.Tensor:
    """Eq. 5: (1/d) sum_j (F_h^j - F_r^j)^2, averaged over the batch."""
    return ((feature_human - feature_robot) ** 2).mean()


def physical_loss(pred: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Eq. 6/7: (1/N) sum_i [max(0, pred_i - upper_i) + max(0, lower_i - pred_i)], averaged over the batch.

    0 inside the limits; outside, its gradient is +1/N above the upper and -1/N below the lower limit
    (per sample, before the batch mean), so gradient descent moves a prediction back inside.
    """
    return (torch.relu(pred - upper) + torch.relu(lower - pred)).mean()


@dataclass(frozen=True)
class LossWeights:
    joint_human: float = 1.0
    joint_robot: float = 1.0
    consistency: float = 1.0
    physical_human: float = 1.0
    physical_robot: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


class TransDexLoss(torch.nn.Module):
    """Eq. 8 over whatever the model produced (a one-branch variant has only its branch's terms)."""

    def __init__(self, joints: JointTable, weights: LossWeights = LossWeights()):
        super().__init__()
        self.weights = weights
        self.register_buffer("lower", torch.tensor(joints.lower, dtype=torch.float32))
        self.register_buffer("upper", torch.tensor(joints.upper, dtype=torch.float32))

    def forward(self, out: dict, truth: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        w = self.weights
        terms: dict[str, tuple[float, torch.Tensor]] = {}
        if "human" in out:
            terms["joint_human"] = (w.joint_human, joint_loss(out["human"], truth))
            terms["physical_human"] = (w.physical_human, physical_loss(out["human"], self.lower, self.upper))
        if "robot" in out:
            terms["joint_robot"] = (w.joint_robot, joint_loss(out["robot"], truth))
            terms["physical_robot"] = (w.physical_robot, physical_loss(out["robot"], self.lower, self.upper))
        if out.get("feature_human") is not None and out.get("feature_robot") is not None:
            terms["consistency"] = (w.consistency, consistency_loss(out["feature_human"], out["feature_robot"]))
        if not terms:
            raise ValueError("the model produced no branch output to take a loss of")
        total = sum(weight * value for weight, value in terms.values())
        logged = {name: float(value.detach()) for name, (_, value) in terms.items()}
        logged["total"] = float(total.detach())
        return total, logged
