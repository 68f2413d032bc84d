"""The DDPM's network: DeepCFD's UNetEx (Ribeiro et al. 2020), the U-Net the seed authors trained.

Imported only by :mod:`knowledge.ddpm` when a DDPM is built, so the rest of the project never pays
torch's import cost.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def _encoder_block(c_in: int, c_out: int, kernel_size: int, layers: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i in range(layers):
        mods += [nn.Conv2d(c_in if i == 0 else c_out, c_out, kernel_size, padding=kernel_size // 2), nn.ReLU()]
    return nn.Sequential(*mods)


def _decoder_block(c_in: int, c_out: int, kernel_size: int, layers: int, final: bool) -> nn.Sequential:
    mods: list[nn.Module] = []
    for i in range(layers):
        a = 2 * c_in if i == 0 else c_in  # the first layer takes the skip concatenation
        b = c_out if i == layers - 1 else c_in
        mods.append(nn.ConvTranspose2d(a, b, kernel_size, padding=kernel_size // 2))
        if not (final and i == layers - 1):  # no activation on the network's last layer
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


class UNetEx(nn.Module):
    """UNetEx with one decoder: encoder blocks of ``layers`` 5×5 convolutions + ReLU, 2×2 max-pool
    with indices; decoder levels max-unpool with those indices, concatenate the skip and apply
    ``layers`` transposed convolutions. With in=3, filters 8/16/32/32, kernel 5, 3 layers it has
    the seed checkpoint's 380 497 parameters.

    x: (B, in_channels, H, W) with H and W divisible by 2**len(filters) -> (B, out_channels, H, W).

    source_skip (ours, not DeepCFD's): add ``skip_scale`` · max(log10 s, −1) to the output, s the
    last input channel (the source's inverse distance, 1 at the source): a cusp of one learned
    height within ten floor radii of the source. The convolutions smooth the steep near-source
    fall-off of a point source's plume and put the maximum downstream of it; this term lets the
    network keep the peak at the source. One parameter, 0 at initialisation.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int = 1,
        kernel_size: int = 5,
        filters: tuple[int, ...] = (8, 16, 32, 32),
        layers: int = 3,
        source_skip: bool = False,
    ):
        super().__init__()
        self.source_skip = source_skip
        if source_skip:
            self.skip_scale = nn.Parameter(torch.zeros(1))
        chans = [in_channels, *filters]
        self.encoders = nn.ModuleList(
            _encoder_block(chans[i], chans[i + 1], kernel_size, layers) for i in range(len(filters))
        )
        decoders = []
        for i in reversed(range(len(filters))):
            decoders.append(
                _decoder_block(
                    filters[i], out_channels if i == 0 else filters[i - 1], kernel_size, layers, final=i == 0
                )
            )
        self.decoders = nn.ModuleList(decoders)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        source = x[:, -1:]
        skips, pooled = [], []
        for enc in self.encoders:
            x = enc(x)
            skips.append(x)
            x = F.max_pool2d(x, 2, 2)
            pooled.append(x)
        for dec in self.decoders:
            skip = skips.pop()
            x = _unpool(x, skip, pooled.pop())
            x = dec(torch.cat([skip, x], dim=1))
        if self.source_skip:
            x = x + self.skip_scale * torch.log10(source.clamp(min=0.1))
        return x


def _unpool(x: torch.Tensor, before: torch.Tensor, pooled: torch.Tensor) -> torch.Tensor:
    """Max-unpooling of ``x`` to the positions where the 2×2 max-pool of ``before`` took its maxima.

    torch's max_unpool2d has no deterministic implementation (it scatters); with non-overlapping
    windows the same result is a nearest-neighbour upsampling masked where ``before`` equals its
    window's maximum. The one difference: a window whose maximum is tied at a positive value puts
    the value at every tied position instead of one.
    """
    up = lambda t: t.repeat_interleave(2, dim=2).repeat_interleave(2, dim=3)  # noqa: E731
    mask = (before == up(pooled)).to(x.dtype)
    return up(x) * mask


class ClippedMean(nn.Module):
    """An ensemble: the mean of its networks' outputs, each clamped to [lo, hi] first (the DDPM's
    t range), so one member's excursion beyond the floor or above the peak cannot dominate."""

    def __init__(self, nets, lo: float, hi: float):
        super().__init__()
        self.nets = nn.ModuleList(nets)
        self.lo, self.hi = lo, hi

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.nets[0](x).clamp(self.lo, self.hi)
        for net in self.nets[1:]:
            out = out + net(x).clamp(self.lo, self.hi)
        return out / len(self.nets)
