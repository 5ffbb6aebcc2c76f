"""A small Vision Transformer with MAE / MVP / timm parameter names (for the VideoDex-MVP ablation).

Default ViT-S/16: embed_dim 384, depth 12, 6 heads, patch 16, MLP ratio 4, qkv bias, pre-norm
blocks, LayerNorm eps 1e-6, a cls token and a (1, 1 + g*g, D) position embedding for a g x g
patch grid at `img_size` (224 -> g = 14). Keys: `cls_token`, `pos_embed`,
`patch_embed.proj.{weight,bias}`, `blocks.N.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}.*`,
`norm.*` -- those of MAE's encoder and of MVP's released ViT checkpoints.

Input: any H, W that are multiples of the patch size; the position embedding of the patch grid
is resized bicubically (as timm and MAE do) when the grid differs from the one of `img_size`.
Feature (`pool`): "cls" (default) = the cls token after the final LayerNorm, the MAE/timm
feature-extraction convention; "mean" = the average of the normalised patch tokens.
Random init: fixed 2-D sin-cos position embedding (trainable here), xavier-uniform linears,
cls token N(0, 0.02).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from videodex.policy.encoders.base import Encoder, EncoderName, UnknownEncoderError

VIT_DEFAULTS: dict[str, int | float | str] = {
    "img_size": 224,
    "patch_size": 16,
    "embed_dim": 384,
    "depth": 12,
    "num_heads": 6,
    "mlp_ratio": 4.0,
    "pool": "cls",
}


def sincos_pos_embed_2d(embed_dim: int, grid_h: int, grid_w: int) -> Tensor:
    """Fixed 2-D sine-cosine position embedding: (grid_h * grid_w, embed_dim), row-major.

    Half the channels encode the row, half the column; embed_dim must be a multiple of 4.
    """
    if embed_dim % 4:
        raise UnknownEncoderError(f"ViT embed_dim must be a multiple of 4, got {embed_dim}")
    quarter = embed_dim // 4
    omega = 1.0 / (10000.0 ** (torch.arange(quarter, dtype=torch.float64) / quarter))
    rows, cols = torch.meshgrid(
        torch.arange(grid_h, dtype=torch.float64),
        torch.arange(grid_w, dtype=torch.float64),
        indexing="ij",
    )

    def one_axis(pos: Tensor) -> Tensor:
        angles = pos.reshape(-1, 1) * omega.reshape(1, -1)
        return torch.cat([angles.sin(), angles.cos()], dim=1)

    return torch.cat([one_axis(rows), one_axis(cols)], dim=1).float()


def resize_pos_embed(pos_embed: Tensor, new_grid: tuple[int, int], n_prefix: int = 1) -> Tensor:
    """Resize a (1, n_prefix + g*g, D) position embedding to (1, n_prefix + h*w, D), bicubic.

    The first `n_prefix` rows (the cls token's) are kept; the patch rows must form a square grid.
    Same grid in and out returns the input unchanged.
    """
    prefix, patches = pos_embed[:, :n_prefix], pos_embed[:, n_prefix:]
    n = patches.shape[1]
    g = math.isqrt(n)
    if g * g != n:
        raise UnknownEncoderError(f"position embedding with {n} patch rows is not a square grid")
    h, w = new_grid
    if (g, g) == (h, w):
        return pos_embed
    dim = patches.shape[2]
    grid = patches.reshape(1, g, g, dim).permute(0, 3, 1, 2).float()
    grid = F.interpolate(grid, size=(h, w), mode="bicubic", align_corners=False)
    patches = grid.permute(0, 2, 3, 1).reshape(1, h * w, dim).to(pos_embed.dtype)
    return torch.cat([prefix, patches], dim=1)


class PatchEmbed(nn.Module):
    """(B, 3, H, W) -> (B, H/p * W/p, D) by a p x p stride-p convolution."""

    def __init__(self, patch_size: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: Tensor) -> Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """Multi-head self-attention with a fused qkv projection (timm layout: q, k, v, heads)."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block: x + attn(norm1(x)), then x + mlp(norm2(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, round(dim * mlp_ratio))

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ViTEncoder(Encoder):
    """ViT trunk -> (B, embed_dim) cls-token (or mean-pooled) features."""

    def __init__(
        self,
        *,
        img_size: int = 224,
        patch_size: int = 16,
        embed_dim: int = 384,
        depth: int = 12,
        num_heads: int = 6,
        mlp_ratio: float = 4.0,
        pool: str = "cls",
    ) -> None:
        given = {
            "img_size": img_size,
            "patch_size": patch_size,
            "embed_dim": embed_dim,
            "depth": depth,
            "num_heads": num_heads,
            "mlp_ratio": mlp_ratio,
            "pool": pool,
        }
        _check_vit_arch(given)
        arch = {k: v for k, v in given.items() if v != VIT_DEFAULTS[k]}
        super().__init__(EncoderName.VIT, out_dim=embed_dim, arch=arch)
        self.input_multiple = patch_size
        self.patch_size = patch_size
        self.pool = pool
        self.grid = img_size // patch_size
        self.patch_embed = PatchEmbed(patch_size, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + self.grid**2, embed_dim))
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)
        self._init_weights()

    def _init_weights(self) -> None:
        with torch.no_grad():
            self.pos_embed[0, 1:] = sincos_pos_embed_2d(self.out_dim, self.grid, self.grid)
        w = self.patch_embed.proj.weight
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.zeros_(self.patch_embed.proj.bias)
        nn.init.normal_(self.cls_token, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised, H and W multiples of the patch size -> (B, embed_dim)."""
        grid = (x.shape[-2] // self.patch_size, x.shape[-1] // self.patch_size)
        tokens = self.patch_embed(x)
        pos = resize_pos_embed(self.pos_embed, grid)
        cls = (self.cls_token + pos[:, :1]).expand(tokens.shape[0], -1, -1)
        tokens = torch.cat([cls, tokens + pos[:, 1:]], dim=1)
        for block in self.blocks:
            tokens = block(tokens)
        tokens = self.norm(tokens)
        return tokens[:, 0] if self.pool == "cls" else tokens[:, 1:].mean(dim=1)


def _check_vit_arch(arch: dict[str, int | float | str]) -> None:
    for key in ("img_size", "patch_size", "embed_dim", "depth", "num_heads"):
        value = arch[key]
        if not isinstance(value, int) or value < 1:
            raise UnknownEncoderError(f"ViT {key} must be a positive int, got {value!r}")
    if arch["embed_dim"] % arch["num_heads"]:
        raise UnknownEncoderError(
            f"ViT embed_dim {arch['embed_dim']} is not divisible by num_heads {arch['num_heads']}"
        )
    if arch["img_size"] % arch["patch_size"]:
        raise UnknownEncoderError(
            f"ViT img_size {arch['img_size']} is not a multiple of patch_size {arch['patch_size']}"
        )
    if arch["pool"] not in ("cls", "mean"):
        raise UnknownEncoderError(f"ViT pool must be 'cls' or 'mean', got {arch['pool']!r}")
    ratio = arch["mlp_ratio"]
    if not isinstance(ratio, int | float) or ratio <= 0:
        raise UnknownEncoderError(f"ViT mlp_ratio must be a positive number, got {ratio!r}")
