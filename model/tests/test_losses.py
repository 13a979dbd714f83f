import pytest
import torch

from transdexnet.losses import LossWeights, TransDexLoss, consistency_loss, joint_loss, physical_loss
from transdexnet.spec import load_joint_table

JOINTS = load_joint_table()
LO = torch.tensor(JOINTS.lower)
HI = torch.tensor(JOINTS.upper)


def test_joint_loss_is_mse():
    pred = torch.zeros(2, 22)
    truth = torch.zeros(2, 22)
    truth[0, 0] = 1.0
    truth[1, 21] = -2.0
    assert joint_loss(pred, truth).item() == pytest.approx((1 + 4) / 44)


def test_consistency_loss_is_feature_mse():
    fh = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    fr = torch.tensor([[1.0, 0.0, 3.0, 5.0]])
    assert consistency_loss(fh, fr).item() == pytest.approx((4 + 1) / 4)
    assert consistency_loss(fh, fh).item() == 0


def test_physical_loss_zero_inside_limits():
    inside = torch.stack([LO, HI, (LO + HI) / 2])  # the limits themselves are inside
    assert physical_loss(inside, LO, HI).item() == 0


def test_physical_loss_outside_limits_and_gradient_points_back():
    q = ((LO + HI) / 2).repeat(1, 1)
    ffj3 = JOINTS.index("FFJ3")
    thj5 = JOINTS.index("THJ5")
    q[0, ffj3] = HI[ffj3] + 0.3  # 0.3 rad past FFJ3's upper limit
    q[0, thj5] = LO[thj5] - 0.1  # 0.1 rad below THJ5's lower limit
    q.requires_grad_(True)
    loss = physical_loss(q, LO, HI)
    assert loss.item() == pytest.approx((0.3 + 0.1) / 22)
    loss.backward()
    g = q.grad[0]
    assert g[ffj3] > 0 and g[thj5] < 0  # descent lowers FFJ3, raises THJ5: back inside
    others = [i for i in range(22) if i not in (ffj3, thj5)]
    assert torch.all(g[others] == 0)
    # A gradient-descent step moves both back toward the limits and lowers the loss.
    stepped = (q - 0.5 * g).detach()
    assert physical_loss(stepped, LO, HI) < loss


def test_total_loss_is_eq8_with_weights():
    truth = torch.zeros(1, 22)
    out = {
        "human": torch.full((1, 22), 0.5),
        "robot": torch.full((1, 22), -0.5),
        "feature_human": torch.ones(1, 8),
        "feature_robot": torch.zeros(1, 8),
    }
    out["human"][0, 0] = HI[0] + 1.0  # 1 rad past FFJ4's upper limit
    fn = TransDexLoss(JOINTS)
    total, terms = fn(out, truth)
    jh = ((0.25 * 21) + (HI[0].item() + 1.0) ** 2) / 22
    jr = 0.25
    # robot -0.5 everywhere: below the lower limit wherever lower > -0.5 (distal/proximal joints at 0 etc.)
    pr = torch.relu(LO - (-0.5)).sum().item() / 22 + torch.relu(torch.tensor(-0.5) - HI).sum().item() / 22
    ph = (1.0 + torch.relu(LO - 0.5).sum().item() + torch.relu(0.5 - HI[1:]).sum().item()) / 22
    assert terms["joint_human"] == pytest.approx(jh, rel=1e-5)
    assert terms["joint_robot"] == pytest.approx(jr, rel=1e-5)
    assert terms["consistency"] == pytest.approx(1.0)
    assert terms["physical_human"] == pytest.approx(ph, rel=1e-5)
    assert terms["physical_robot"] == pytest.approx(pr, rel=1e-5)
    assert total.item() == pytest.approx(jh + jr + 1.0 + ph + pr, rel=1e-5)
    weighted, _ = TransDexLoss(JOINTS, LossWeights(consistency=0.0, physical_robot=2.0))(out, truth)
    assert weighted.item() == pytest.approx(jh + jr + ph + 2 * pr, rel=1e-5)


def test_one_branch_variant_has_only_its_terms():
    _, terms = TransDexLoss(JOINTS)({"human": torch.zeros(2, 22), "feature_human": None}, torch.zeros(2, 22))
    assert set(terms) == {"joint_human", "physical_human", "total"}
