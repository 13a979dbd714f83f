"""TransDexNet (the paper's section III) and its ablation variants.

Each branch: ViT backbone -> Transformer decoder (22 learned joint queries, cross-attending to the
backbone's tokens) -> regression head (one linear unit per joint query) -> 22 joint angles in radians.
Two branches, human and robot, with independent backbones and decoders (the paper: "the first two
modules of each branch are trained with independent parameters"). One alignment layer
(Linear + LayerNorm, shared by both branches) maps both branches' features into a common space:

- Pre-Align: after the ViT, on all its tokens; the decoder attends to the aligned tokens. F_h, F_r of
  the consistency loss are the aligned CLS tokens.
- Post-Align: after the decoder, on the 22 joint features; the head reads the aligned features.
  F_h, F_r are the aligned joint features averaged over the joints.
- Shared: one regression head for both branches; Non-Shared: one head per branch.
- OnlyHuman / OnlyRobot: one branch (backbone, decoder, head), no alignment layer, no consistency loss.

The network takes float RGB in [0, 1], NCHW; ImageNet mean/std normalisation is inside the network
(and so inside the exported ONNX graph): the daemon feeds u8 RGB / 255.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .spec import N_JOINTS

# The normalisation ViT-B/16 is conventionally trained with (ImageNet statistics, RGB order).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

VARIANTS = (
    "pre-align-shared",
    "pre-align-nonshared",
    "post-align-shared",
    "post-align-nonshared",
    "only-human",
    "only-robot",
)


@dataclass(frozen=True)
class ModelConfig:
    name: str = "full"
    variant: str = "pre-align-shared"
    image_size: int = 224
    patch_size: int = 16
    width: int = 768  # ViT width = alignment dimension = decoder width
    vit_layers: int = 12
    vit_heads: int = 12
    decoder_layers: int = 8
    decoder_heads: int = 8
    mlp_ratio: int = 4
    n_joints: int = N_JOINTS

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; one of {', '.join(VARIANTS)}")
        if self.image_size % self.patch_size:
            raise ValueError(f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")
        for heads, what in ((self.vit_heads, "vit_heads"), (self.decoder_heads, "decoder_heads")):
            if self.width % heads:
                raise ValueError(f"width {self.width} is not a multiple of {what} {heads}")

    @property
    def has_human(self) -> bool:
        return self.variant != "only-robot"

    @property
    def has_robot(self) -> bool:
        return self.variant != "only-human"

    @property
    def align(self) -> str | None:
        return self.variant.split("-")[0] if self.variant.startswith(("pre-", "post-")) else None

    @property
    def shared_head(self) -> bool:
        return not self.variant.endswith("nonshared")

    def to_dict(self) -> dict:
        return asdict(self)


CONFIGS = {
    # The paper's: ViT-B/16 (12 layers, 12 heads, width 768), alignment 768, decoder 8 layers, 8 heads.
    "full": ModelConfig(),
    # For tests and CPU experiments: 7x7 patches of 32 px, width 64, 2 layers and 2 heads everywhere.
    "tiny": ModelConfig(
        name="tiny", patch_size=32, width=64, vit_layers=2, vit_heads=2, decoder_layers=2, decoder_heads=2
    ),
}


def load_config(spec: str, variant: str | None = None) -> ModelConfig:
    """'tiny', 'light', 'full' or a JSON file of ModelConfig fields (a "base" key starts from a named config)."""
    if spec in CONFIGS:
        cfg = CONFIGS[spec]
    else:
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"config {spec!r} is neither one of {sorted(CONFIGS)} nor a JSON file")
        fields = json.loads(path.read_text())
        base = CONFIGS[fields.pop("base", "full")]
        unknown = set(fields) - set(base.to_dict())
        if unknown:
            raise ValueError(f"{path}: unknown config keys {sorted(unknown)}")
        fields.setdefault("name", path.stem)
        cfg = replace(base, **fields)
    if variant is not None:
        cfg = replace(cfg, variant=variant)
    return cfg


class Attention(nn.Module):
    """Multi-head attention written out (matmul + softmax), so both ONNX exporters map it plainly."""

    def __init__(self, width: int, heads: int, cross: bool = False):
        super().__init__()
        self.heads = heads
        if cross:
            self.q = nn.Linear(width, width)
            self.kv = nn.Linear(width, 2 * width)
        else:
            self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.cross = cross

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        b, n, d = x.shape
        h = self.heads
        if self.cross:
            q = self.q(x)
            k, v = self.kv(memory).chunk(2, dim=-1)
        else:
            q, k, v = self.qkv(x).chunk(3, dim=-1)
        q = q.reshape(b, n, h, d // h).transpose(1, 2)
        k = k.reshape(b, k.shape[1], h, d // h).transpose(1, 2)
        v = v.reshape(b, v.shape[1], h, d // h).transpose(1, 2)
        att = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(d // h))
        out = att.softmax(dim=-1) @ v
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Sequential):
    def __init__(self, width: int, ratio: int):
        super().__init__(nn.Linear(width, ratio * width), nn.GELU(), nn.Linear(ratio * width, width))


class EncoderBlock(nn.Module):
    """Pre-LN ViT block (as timm's vit_base_patch16_224)."""

    def __init__(self, width: int, heads: int, ratio: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(width, eps=1e-6)
        self.attn = Attention(width, heads)
        self.norm2 = nn.LayerNorm(width, eps=1e-6)
        self.mlp = Mlp(width, ratio)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ViT(nn.Module):
    """Patch embedding, CLS token, learned position embedding, pre-LN blocks, final LayerNorm.

    Returns all tokens [B, 1 + P, D]; token 0 is CLS, the branch's latent feature F (eq. 2).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.width
        n_patches = (cfg.image_size // cfg.patch_size) ** 2
        self.patch = nn.Conv2d(3, d, kernel_size=cfg.patch_size, stride=cfg.patch_size)
        self.cls = nn.Parameter(torch.zeros(1, 1, d))
        self.pos = nn.Parameter(torch.zeros(1, 1 + n_patches, d))
        self.blocks = nn.ModuleList(EncoderBlock(d, cfg.vit_heads, cfg.mlp_ratio) for _ in range(cfg.vit_layers))
        self.norm = nn.LayerNorm(d, eps=1e-6)
        nn.init.trunc_normal_(self.pos, std=0.02)
        nn.init.normal_(self.cls, std=1e-6)

    def forward(self, x):
        x = self.patch(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], dim=1) + self.pos
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


class DecoderBlock(nn.Module):
    """Pre-LN Transformer decoder block: self-attention over the joint queries, cross-attention to the
    (normalised) image tokens, MLP."""

    def __init__(self, width: int, heads: int, ratio: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.self_attn = Attention(width, heads)
        self.norm2 = nn.LayerNorm(width)
        self.norm_memory = nn.LayerNorm(width)
        self.cross_attn = Attention(width, heads, cross=True)
        self.norm3 = nn.LayerNorm(width)
        self.mlp = Mlp(width, ratio)

    def forward(self, x, memory):
        x = x + self.self_attn(self.norm1(x))
        x = x + self.cross_attn(self.norm2(x), self.norm_memory(memory))
        return x + self.mlp(self.norm3(x))


class JointDecoder(nn.Module):
    """22 learned joint queries attend to the image tokens; out: one D-dim feature per joint."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(1, cfg.n_joints, cfg.width) * 0.02)
        self.blocks = nn.ModuleList(
            DecoderBlock(cfg.width, cfg.decoder_heads, cfg.mlp_ratio) for _ in range(cfg.decoder_layers)
        )
        self.norm = nn.LayerNorm(cfg.width)

    def forward(self, memory):
        x = self.queries.expand(memory.shape[0], -1, -1)
        for block in self.blocks:
            x = block(x, memory)
        return self.norm(x)


class AlignmentLayer(nn.Sequential):
    """Linear + LayerNorm into the shared (768-dim at full size) feature space."""

    def __init__(self, width: int):
        super().__init__(nn.Linear(width, width), nn.LayerNorm(width))


class RegressionHead(nn.Module):
    """One linear unit read out of each joint feature: [B, 22, D] -> [B, 22] radians."""

    def __init__(self, width: int):
        super().__init__()
        self.fc = nn.Linear(width, 1)

    def forward(self, x):
        return self.fc(x).squeeze(-1)


class Branch(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.vit = ViT(cfg)
        self.decoder = JointDecoder(cfg)


class TransDexNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.human = Branch(cfg) if cfg.has_human else None
        self.robot = Branch(cfg) if cfg.has_robot else None
        self.align = AlignmentLayer(cfg.width) if cfg.align else None
        self.head = RegressionHead(cfg.width)
        # Non-Shared: the robot branch has its own head.
        self.robot_head = RegressionHead(cfg.width) if (cfg.align and not cfg.shared_head) else None

    def branch(self, which: str, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """image float [B,3,H,W] in [0,1] -> (joints [B,22] rad, latent feature [B,D] or None)."""
        branch = self.human if which == "human" else self.robot
        if branch is None:
            raise ValueError(f"variant {self.cfg.variant} has no {which} branch")
        x = (image - self.mean) / self.std
        tokens = branch.vit(x)
        feature = None
        if self.cfg.align == "pre":
            tokens = self.align(tokens)
            feature = tokens[:, 0]
        joint_features = branch.decoder(tokens)
        if self.cfg.align == "post":
            joint_features = self.align(joint_features)
            feature = joint_features.mean(dim=1)
        head = self.robot_head if (which == "robot" and self.robot_head is not None) else self.head
        return head(joint_features), feature

    def forward(self, human: torch.Tensor | None, robot: torch.Tensor | None) -> dict:
        out = {}
        if self.human is not None and human is not None:
            out["human"], out["feature_human"] = self.branch("human", human)
        if self.robot is not None and robot is not None:
            out["robot"], out["feature_robot"] = self.branch("robot", robot)
        return out

    @property
    def inference_domain(self) -> str:
        """The branch used at inference: human, except OnlyRobot (a reference run on robot images)."""
        return "human" if self.human is not None else "robot"


class InferenceBranch(nn.Module):
    """The one branch that is exported: image [B,3,H,W] in [0,1] -> joints [B,22] rad."""

    def __init__(self, net: TransDexNet):
        super().__init__()
        self.net = net
        self.domain = net.inference_domain

    def forward(self, image):
        return self.net.branch(self.domain, image)[0]


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def inference_parameters(net: TransDexNet) -> int:
    """Parameters the exported (inference) branch uses: its backbone and decoder, alignment, head."""
    branch = net.human if net.inference_domain == "human" else net.robot
    head = net.robot_head if (net.inference_domain == "robot" and net.robot_head is not None) else net.head
    parts = [branch, head] + ([net.align] if net.align is not None else [])
    return sum(count_parameters(m) for m in parts)


def inference_macs(cfg: ModelConfig) -> dict[str, int]:
    """Multiply-accumulates of one image through the exported branch, by part: every matmul, the
    attention products and the patch convolution (what torch.utils.flop_counter counts, FLOPs = 2 x
    MACs; model/tests/test_model.py checks it). LayerNorm, softmax, GELU and the additions are left
    out: they are O(tokens x width), under 1 % here."""
    d, r, q = cfg.width, cfg.mlp_ratio, cfg.n_joints
    n = 1 + (cfg.image_size // cfg.patch_size) ** 2  # tokens: CLS + patches
    patches = n - 1
    block = 3 * n * d * d + 2 * n * n * d + n * d * d + 2 * r * n * d * d  # qkv, QK^T and AV, proj, MLP
    decoder_block = (
        3 * q * d * d + 2 * q * q * d + q * d * d  # self-attention over the queries
        + q * d * d + 2 * n * d * d + 2 * q * n * d + q * d * d  # cross-attention to the n tokens
        + 2 * r * q * d * d  # MLP
    )
    align = {"pre": n * d * d, "post": q * d * d, None: 0}[cfg.align]
    parts = {
        "patch_embedding": patches * 3 * cfg.patch_size**2 * d,
        "vit_blocks": cfg.vit_layers * block,
        "alignment": align,
        "decoder": cfg.decoder_layers * decoder_block,
        "head": q * d,
    }
    parts["total"] = sum(parts.values())
    return parts


def build(cfg: ModelConfig, device: str | torch.device = "cpu") -> TransDexNet:
    with torch.device(device):
        return TransDexNet(cfg)


# The smaller backbone the paper leaves to future work, sized for CPU inference (docs/TRANSDEXNET.md,
# "Light configuration"): 16-px patches as ViT-B/16 (14x14 tokens: a finger stays several tokens wide),
# width 128 (head dimension 32), 6 ViT layers, a 2-layer decoder; 0.34 GMAC per image, 1/62 of full's.
# Added here, below the network's code, on purpose: the dynamo exporter records source line numbers in
# the ONNX file, and lines inserted above the forward methods would change the shipped model's bytes
# when scripts/train-shipped-model.sh rebuilds it.
CONFIGS["light"] = ModelConfig(
    name="light", patch_size=16, width=128, vit_layers=6, vit_heads=4, decoder_layers=2, decoder_heads=4
)


__all__ = [
    "CONFIGS",
    "VARIANTS",
    "ModelConfig",
    "TransDexNet",
    "InferenceBranch",
    "build",
    "count_parameters",
    "inference_macs",
    "inference_parameters",
    "load_config",
]
