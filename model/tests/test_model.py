import json

import pytest
import torch

from transdexnet.model import (
    CONFIGS,
    VARIANTS,
    InferenceBranch,
    build,
    count_parameters,
    inference_macs,
    inference_parameters,
    load_config,
)

# ViT-B/16 without a classifier: the same count as timm's vit_base_patch16_224(num_classes=0):
# patch conv 590,592 + CLS 768 + positions 197*768 + 12 blocks * 7,087,872 + final LayerNorm 1,536.
VIT_B16 = 85_798_656
# Linear(768, 768) + LayerNorm(768).
ALIGNMENT = 768 * 768 + 768 + 2 * 768
# 22 queries * 768 + 8 blocks * (2 attentions * 2,362,368 + MLP 4,722,432 + 4 LayerNorms * 1,536)
# + final LayerNorm 1,536; the head is Linear(768, 1).
DECODER = 22 * 768 + 8 * (2 * 2_362_368 + 4_722_432 + 4 * 1_536) + 1_536
HEAD = 769


def test_full_config_is_vit_b16_with_the_papers_decoder_and_counts():
    cfg = CONFIGS["full"]
    assert (cfg.patch_size, cfg.width, cfg.vit_layers, cfg.vit_heads, cfg.decoder_layers, cfg.decoder_heads) == (
        16, 768, 12, 12, 8, 8)
    assert cfg.variant == "pre-align-shared"
    net = build(cfg, "meta")  # no memory, no training: shapes and counts only
    assert count_parameters(net.human.vit) == VIT_B16
    assert count_parameters(net.robot.vit) == VIT_B16
    assert count_parameters(net.align) == ALIGNMENT == 592_128
    assert count_parameters(net.human.decoder) == DECODER
    assert count_parameters(net.head) == HEAD
    assert net.robot_head is None  # shared head
    # The exported human branch: 162,036,481, as the feasibility note measured.
    assert inference_parameters(net) == VIT_B16 + ALIGNMENT + DECODER + HEAD == 162_036_481
    assert count_parameters(net) == 2 * VIT_B16 + ALIGNMENT + 2 * DECODER + HEAD == 323_480_065
    x = torch.empty(2, 3, 224, 224, device="meta")
    out = net(x, x)
    assert out["human"].shape == out["robot"].shape == (2, 22)
    assert out["feature_human"].shape == out["feature_robot"].shape == (2, 768)


def test_full_variant_counts():
    counts = {v: count_parameters(build(load_config("full", v), "meta")) for v in VARIANTS}
    two_branches = 2 * VIT_B16 + ALIGNMENT + 2 * DECODER + HEAD
    assert counts["pre-align-shared"] == counts["post-align-shared"] == two_branches
    assert counts["pre-align-nonshared"] == counts["post-align-nonshared"] == two_branches + HEAD
    assert counts["only-human"] == counts["only-robot"] == VIT_B16 + DECODER + HEAD


@pytest.mark.parametrize("variant", VARIANTS)
def test_tiny_variants_forward(variant):
    torch.manual_seed(0)
    net = build(load_config("tiny", variant))
    x = torch.rand(3, 3, 224, 224)
    out = net(x, x)
    assert ("human" in out) == (variant != "only-robot")
    assert ("robot" in out) == (variant != "only-human")
    for k in ("human", "robot"):
        if k in out:
            assert out[k].shape == (3, 22) and torch.isfinite(out[k]).all()
    aligned = variant.startswith(("pre-", "post-"))
    assert (out.get("feature_human") is not None) == aligned
    if aligned:
        assert out["feature_human"].shape == (3, 64)
        assert (net.robot_head is None) == variant.endswith("-shared")


def test_nonshared_heads_differ_and_shared_is_one():
    x = torch.rand(1, 3, 224, 224)
    net = build(load_config("tiny", "pre-align-shared"))
    # With a shared head, the robot branch run on the human branch's weights gives the same output.
    net.robot.load_state_dict(net.human.state_dict())
    out = net(x, x)
    assert torch.equal(out["human"], out["robot"])
    net = build(load_config("tiny", "pre-align-nonshared"))
    net.robot.load_state_dict(net.human.state_dict())
    out = net(x, x)
    assert not torch.allclose(out["human"], out["robot"])


def test_normalisation_is_inside_the_network():
    net = build(CONFIGS["tiny"]).eval()
    seen = {}

    def grab(module, inputs, output):
        seen["in"] = inputs[0]

    net.human.vit.patch.register_forward_hook(grab)
    mean = net.mean.expand(1, 3, 224, 224).clone()
    net.branch("human", mean)
    # An image equal to the ImageNet mean (in [0,1] units) reaches the patch embedding as zeros.
    assert seen["in"].abs().max() < 1e-6
    white = torch.ones(1, 3, 224, 224)
    seen.clear()
    net.branch("human", white)
    want = (1 - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor([0.229, 0.224, 0.225])
    assert torch.allclose(seen["in"][0, :, 0, 0], want)


def test_config_from_json(tmp_path):
    path = tmp_path / "small.json"
    path.write_text(json.dumps({"base": "tiny", "width": 32, "variant": "post-align-nonshared"}))
    cfg = load_config(str(path))
    assert (cfg.width, cfg.patch_size, cfg.variant, cfg.name) == (32, 32, "post-align-nonshared", "small")
    path.write_text(json.dumps({"base": "tiny", "widht": 32}))
    with pytest.raises(ValueError, match="unknown config keys"):
        load_config(str(path))
    with pytest.raises(ValueError, match="neither one of"):
        load_config("huge")
    with pytest.raises(ValueError, match="unknown variant"):
        load_config("tiny", "pre-align")
    with pytest.raises(ValueError, match="not a multiple"):
        load_config("tiny").__class__(width=100, vit_heads=12)


def vit_parameters(patch: int, d: int, layers: int, ratio: int = 4) -> int:
    """Patch conv + CLS + positions + pre-LN blocks (2 LayerNorms, qkv, proj, MLP) + final LayerNorm."""
    tokens = 1 + (224 // patch) ** 2
    block = 2 * 2 * d + (3 * d * d + 3 * d) + (d * d + d) + (ratio * d * d + ratio * d) + (ratio * d * d + d)
    return (3 * patch * patch * d + d) + d + tokens * d + layers * block + 2 * d


def decoder_parameters(d: int, layers: int, ratio: int = 4, queries: int = 22) -> int:
    """Queries + blocks (4 LayerNorms, self-attention, cross-attention q / kv / proj, MLP) + final LayerNorm."""
    attention = 4 * d * d + 4 * d
    block = 4 * 2 * d + attention + attention + (ratio * d * d + ratio * d) + (ratio * d * d + d)
    return queries * d + layers * block + 2 * d


def test_light_config_counts():
    cfg = CONFIGS["light"]
    assert (cfg.patch_size, cfg.width, cfg.vit_layers, cfg.vit_heads, cfg.decoder_layers, cfg.decoder_heads) == (
        16, 128, 6, 4, 2, 4)
    assert cfg.variant == "pre-align-shared" and cfg.image_size == 224
    # The formulas give the paper's counts at full size (timm's ViT-B/16, the decoder above) ...
    assert vit_parameters(16, 768, 12) == VIT_B16 and decoder_parameters(768, 8) == DECODER
    # ... and light's.
    net = build(cfg, "meta")
    vit, dec, align, head = vit_parameters(16, 128, 6), decoder_parameters(128, 2), 128 * 128 + 3 * 128, 129
    assert count_parameters(net.human.vit) == vit == 1_313_664
    assert count_parameters(net.human.decoder) == dec == 532_736
    assert count_parameters(net.align) == align and count_parameters(net.head) == head
    assert inference_parameters(net) == vit + align + dec + head == 1_863_297
    assert count_parameters(net) == 2 * vit + align + 2 * dec + head == 3_709_697
    out = net(torch.empty(1, 3, 224, 224, device="meta"), None)
    assert out["human"].shape == (1, 22) and out["feature_human"].shape == (1, 128)


@pytest.mark.parametrize("name,variant", [("tiny", v) for v in VARIANTS] + [("light", None), ("full", None)])
def test_inference_macs_match_torchs_flop_counter(name, variant):
    from torch.utils.flop_counter import FlopCounterMode

    cfg = load_config(name, variant)
    branch = InferenceBranch(build(cfg, "meta")).eval()  # meta: shapes only, no memory or arithmetic
    with FlopCounterMode(display=False) as counter:
        branch(torch.empty(1, 3, 224, 224, device="meta"))
    macs = inference_macs(cfg)
    assert counter.get_total_flops() == 2 * macs["total"] == 2 * sum(v for k, v in macs.items() if k != "total")


def test_inference_macs_of_the_named_configs():
    full = inference_macs(CONFIGS["full"])
    # ViT-B/16's 17.56 GMAC (timm's published 17.6 "GFLOPs" count multiply-adds), the 8-layer decoder
    # 3.37 GMAC: its 22 queries' projections and MLPs (1.45) and the image tokens' keys and values (1.86).
    assert full["patch_embedding"] + full["vit_blocks"] == 17_563_060_224
    assert full["decoder"] == 3_371_655_168 and full["total"] == 21_050_927_616
    assert inference_macs(CONFIGS["light"])["total"] == 339_969_280  # 1/62 of full
    assert inference_macs(CONFIGS["tiny"])["total"] == 19_143_040
