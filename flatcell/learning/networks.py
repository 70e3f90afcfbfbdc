"""The Proposal Network (PN) and Action Network (AN) of paper §3.2.2–3.2.3.

PN: a U-Net over I_seg. Four encoder blocks (two 3×3 conv + BN + ReLU, then max-pool), a
bottleneck, and a decoder of transposed convolutions with skips. The candidate map is not
convolved: it is max-pooled to every decoder stage's resolution and concatenated there. The
output I_grasp* is a sigmoid map.

AN: I_seg and I_grasp* concatenated through four conv + max-pool stages; the mask through four
levels of Haar-wavelet downsampling (HWD); at each stage the two are fused by cross-attention
(the main branch's pixels are the queries, the wavelet features the keys and values). Attention
over every pixel is quadratic (128² queries × 128² keys at the first stage of a 256² image is
2.7e8 pairs), so keys and values are average-pooled to at most ``kv_side``² tokens (16² = 256):
the cost is then linear in the pixels, 4.2e6 pairs at the first stage. The authors' gating fusion
x·(1 + α·HWD(mask)) is the alternative (``fusion="gating"``). Output a = [x1, y1, x2, y2] in
[0, 1] (image-normalised), left point first.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

Fusion = Literal["attention", "gating"]


def double_conv(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class ProposalNet(nn.Module):
    def __init__(self, in_channels: int = 1, width: int = 16) -> None:
        super().__init__()
        w = [width, 2 * width, 4 * width, 8 * width]
        self.enc = nn.ModuleList([double_conv(in_channels, w[0]), double_conv(w[0], w[1]),
                                  double_conv(w[1], w[2]), double_conv(w[2], w[3])])
        self.bottleneck = double_conv(w[3], w[3])
        self.up = nn.ModuleList([nn.ConvTranspose2d(w[3], w[3], 2, stride=2),
                                 nn.ConvTranspose2d(w[3], w[2], 2, stride=2),
                                 nn.ConvTranspose2d(w[2], w[1], 2, stride=2),
                                 nn.ConvTranspose2d(w[1], w[0], 2, stride=2)])
        # Each decoder stage sees: upsampled features + the skip + one candidate channel.
        self.dec = nn.ModuleList([double_conv(w[3] + w[3] + 1, w[3]),
                                  double_conv(w[2] + w[2] + 1, w[2]),
                                  double_conv(w[1] + w[1] + 1, w[1]),
                                  double_conv(w[0] + w[0] + 1, w[0])])
        self.head = nn.Conv2d(w[0], 1, 1)

    def decoder_parameters(self) -> list[nn.Parameter]:
        """What joint RL fine-tunes (paper §3.3): the decoder and the head."""
        return [p for m in (self.up, self.dec, self.head) for p in m.parameters()]

    def forward(self, seg: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """seg (B, C, H, W) in [0, 1], candidates (B, 1, H, W) in {0, 1}
        → (B, 1, H, W) in (0, 1)."""
        skips = []
        x = seg
        for block in self.enc:
            x = block(x)
            skips.append(x)
            x = F.max_pool2d(x, 2)
        x = self.bottleneck(x)
        for up, dec, skip in zip(self.up, self.dec, reversed(skips), strict=True):
            x = up(x)
            cand = F.adaptive_max_pool2d(candidates, skip.shape[-2:])  # pooled, never convolved
            x = dec(torch.cat([x, skip, cand], dim=1))
        return torch.sigmoid(self.head(x))


def haar_downsample(x: torch.Tensor) -> torch.Tensor:
    """One level of the Haar wavelet transform:
    (B, C, H, W) → (B, 4C, H/2, W/2) [LL, LH, HL, HH]."""
    a, b = x[..., 0::2, 0::2], x[..., 0::2, 1::2]
    c, d = x[..., 1::2, 0::2], x[..., 1::2, 1::2]
    return torch.cat([(a + b + c + d) / 2, (a - b + c - d) / 2,
                      (a + b - c - d) / 2, (a - b - c + d) / 2], dim=1)


class HWDStage(nn.Module):
    """Haar downsampling then a 1×1 conv to the main branch's width at that stage."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(4 * c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out),
                                  nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(haar_downsample(x))


class CrossAttentionFusion(nn.Module):
    """Main-branch pixels attend to the wavelet features (pooled to kv_side² tokens)."""

    def __init__(self, channels: int, *, heads: int = 4, kv_side: int = 16) -> None:
        super().__init__()
        self.kv_side = kv_side
        self.norm_q = nn.LayerNorm(channels)
        self.norm_kv = nn.LayerNorm(channels)
        self.attn = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.gamma = nn.Parameter(torch.zeros(1))  # starts as identity; learns how much to mix

    def forward(self, x: torch.Tensor, guide: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        side = min(self.kv_side, guide.shape[-1])
        kv = F.adaptive_avg_pool2d(guide, side).flatten(2).transpose(1, 2)
        q = x.flatten(2).transpose(1, 2)
        out, _ = self.attn(self.norm_q(q), self.norm_kv(kv), self.norm_kv(kv), need_weights=False)
        return x + self.gamma * out.transpose(1, 2).reshape(b, c, h, w)


class GatingFusion(nn.Module):
    """The authors' code: x · (1 + α · HWD(mask)), α learnt."""

    def __init__(self, channels: int, **_: int) -> None:
        super().__init__()
        self.alpha = nn.Parameter(torch.zeros(1))

    def forward(self, x: torch.Tensor, guide: torch.Tensor) -> torch.Tensor:
        return x * (1 + self.alpha * guide)


class MaskFusedTrunk(nn.Module):
    """The AN's convolutional trunk: [I_seg, I_grasp*] through conv + max-pool stages, the mask
    through Haar-wavelet stages, fused at every stage. The critic's state goes through the same."""

    def __init__(self, in_channels: int = 2, widths: tuple[int, ...] = (32, 64, 128, 256),
                 fusion: Fusion = "attention", kv_side: int = 16) -> None:
        super().__init__()
        self.stages = nn.ModuleList()
        self.hwd = nn.ModuleList()
        self.fuse = nn.ModuleList()
        c_in, m_in = in_channels, 1
        fusion_cls = CrossAttentionFusion if fusion == "attention" else GatingFusion
        for w in widths:
            self.stages.append(nn.Sequential(nn.Conv2d(c_in, w, 3, padding=1, bias=False),
                                             nn.BatchNorm2d(w), nn.ReLU(inplace=True)))
            self.hwd.append(HWDStage(m_in, w))
            self.fuse.append(fusion_cls(w, kv_side=kv_side))
            c_in, m_in = w, w

    def features(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x, m = torch.cat([seg, grasp], dim=1), mask
        for stage, hwd, fuse in zip(self.stages, self.hwd, self.fuse, strict=True):
            x = F.max_pool2d(stage(x), 2)
            m = hwd(m)
            x = fuse(x, m)
        return x


class ActionNet(MaskFusedTrunk):
    def __init__(self, in_channels: int = 2, widths: tuple[int, ...] = (32, 64, 128, 256),
                 image_size: int = 256, fusion: Fusion = "attention",
                 kv_side: int = 16) -> None:
        super().__init__(in_channels, widths, fusion, kv_side)
        side = image_size // 2 ** len(widths)
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(widths[-1] * side * side, 128),
                                  nn.ReLU(inplace=True), nn.Dropout(0.3), nn.Linear(128, 64),
                                  nn.ReLU(inplace=True), nn.Dropout(0.3), nn.Linear(64, 4))

    def forward(self, seg: torch.Tensor, grasp: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) each → (B, 4): [x_left, y_left, x_right, y_right] / image size."""
        return torch.sigmoid(self.head(self.features(seg, grasp, mask)))
