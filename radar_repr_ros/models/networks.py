"""The paper's networks (Table "Neural network architectures"), torch.

* RA/RD encoder: conv 16, 16, 32, 32 (3x3, downsampling), linear 1024, linear 64 -> 32 means and
  32 softplus standard deviations.
* Chirp encoder: conv 512, 512, 32, linear 512, linear 64, on the first TX1 + TX2 chirp pair
  (one 8-element virtual-array snapshot x 256 samples).
* Decoder: linear 1024, linear 4096, conv 32, 32, 16, 16, 1 (3x3, stride 1, padding 1) with
  nearest-neighbour upsampling back to the map size (256 x 128); no output activation for RD,
  sigmoid for RA.  LeakyReLU everywhere else.
* VAE kinds: "rd" (RD map -> RD map), "ra" (RA map -> RA map), "chirp" (raw chirp pair -> RA and
  RD maps, two decoders), "chirp_fft" (same network, range-FFT amplitude and phase input), and
  ours, "rd_ra" (the RD and the RA map as two input channels of the map encoder -> RD and RA
  maps, two decoders: one latent that carries both Doppler and angle).

Choices the paper leaves open are marked ``OPEN:`` next to the layer they affect.  Shapes are
derived from the radar configuration (``R = num_samples`` range bins, ``D = num_chirps`` Doppler
bins, ``A = num_angle_bins`` angle bins, ``V = num_virtual``, ``S = num_samples``), so tests run
the same architecture on tiny configurations; for Table I the flattened encoder features are
32 x 16 x 8 = 4096, exactly the decoder's "linear 4096".
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

LATENT = 32
#: OPEN: LeakyReLU slope (the paper names the activation only): PyTorch's default 0.01.
LEAKY_SLOPE = 0.01
#: OPEN: a floor on the softplus standard deviation, so log(std) in the KL stays finite.
MIN_STD = 1e-4


def _act() -> nn.Module:
    return nn.LeakyReLU(LEAKY_SLOPE)


def _conv_out(n: int, stride: int) -> int:
    return (n + 2 * 1 - 3) // stride + 1  # 3x3 kernel, padding 1


def conv_stack(
    chans: tuple[int, ...], strides, shape: tuple[int, int]
) -> tuple[nn.Sequential, tuple[int, int, int]]:
    """3x3 padding-1 convolutions ``chans[0] -> chans[1] -> ...`` with the given strides, each
    followed by LeakyReLU; returns the stack and its output shape (channels, H, W) for
    ``shape``."""
    h, w = shape
    layers: list[nn.Module] = []
    for (cin, cout), stride in zip(zip(chans[:-1], chans[1:], strict=True), strides, strict=True):
        layers += [nn.Conv2d(cin, cout, 3, stride=stride, padding=1), _act()]
        h, w = _conv_out(h, stride[0]), _conv_out(w, stride[1])
    return nn.Sequential(*layers), (chans[-1], h, w)


class GaussianHead(nn.Module):
    """Linear to 2 * latent: means (no activation) and softplus standard deviations."""

    def __init__(self, in_features: int, latent: int = LATENT) -> None:
        super().__init__()
        self.latent = latent
        self.linear = nn.Linear(in_features, 2 * latent)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.linear(h)
        mean, pre = out[:, : self.latent], out[:, self.latent :]
        return mean, F.softplus(pre) + MIN_STD


class MapEncoder(nn.Module):
    """RD / RA encoder: (N, channels, R, C) maps in (0, 1) -> mean, std (N, 32) each
    (``channels`` 1, or 2 for "rd_ra": RD and RA stacked).

    OPEN: "downsampling" is done by the convolutions themselves, each with stride 2 (padding 1),
    halving both axes four times (256 x 128 -> 16 x 8); no pooling layers, no normalization layers.
    """

    def __init__(
        self, map_shape: tuple[int, int], latent: int = LATENT, channels: int = 1
    ) -> None:
        super().__init__()
        self.features, self.feature_shape = conv_stack(
            (channels, 16, 16, 32, 32), [(2, 2)] * 4, map_shape
        )
        self.fc = nn.Sequential(
            nn.Flatten(), nn.Linear(math.prod(self.feature_shape), 1024), _act()
        )
        self.head = GaussianHead(1024, latent)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.fc(self.features(x)))


class ChirpEncoder(nn.Module):
    """Chirp encoder: (N, 2, V, S) -> mean, std (N, 32) each.

    Input channels (OPEN): two real channels over the (virtual antenna, fast time) grid: for
    "chirp" the compressed real and imaginary parts of the raw ADC of the first TX1 and TX2 chirps
    (see :mod:`radar_repr_ros.models.inputs`), for "chirp_fft" the range-FFT log amplitude and the
    phase.  OPEN: strides.  A 512-channel 3x3 convolution at the full 8 x 256 resolution would
    cost ~5 GMAC per frame, so the first two convolutions downsample by (2, 4) and the third by
    (2, 2): 8 x 256 -> 4 x 64 -> 2 x 16 -> 1 x 8, ~80 MMAC per frame (the 512 -> 512 layer is 95 %
    of it), flattened 32 x 1 x 8 = 256 features.
    """

    STRIDES = ((2, 4), (2, 4), (2, 2))

    def __init__(self, input_shape: tuple[int, int, int], latent: int = LATENT) -> None:
        super().__init__()
        cin, v, s = input_shape
        self.features, self.feature_shape = conv_stack((cin, 512, 512, 32), self.STRIDES, (v, s))
        self.fc = nn.Sequential(
            nn.Flatten(), nn.Linear(math.prod(self.feature_shape), 512), _act()
        )
        self.head = GaussianHead(512, latent)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.fc(self.features(x)))


class MapDecoder(nn.Module):
    """Decoder: z (N, 32) -> map (N, 1, R, C).

    linear 1024, linear 4096 (= 32 x R/16 x C/16), then five 3x3 stride-1 padding-1 convolutions
    32, 32, 16, 16, 1.  OPEN: where the upsampling sits.  The first convolution runs at R/16 x
    C/16 and each later one follows a 2x nearest-neighbour upsampling, so the fifth (16 -> 1) runs
    at the full R x C.  Upsampling before the first convolution instead would cost ~3.6x more
    (141 vs 39 MMAC per frame for 256 x 128), which this CPU-only reproduction cannot afford.
    ``sigmoid_output``: True for RA (paper), False for RD (no output activation).
    """

    def __init__(
        self, map_shape: tuple[int, int], sigmoid_output: bool, latent: int = LATENT
    ) -> None:
        super().__init__()
        r, c = map_shape
        if r % 16 or c % 16:
            raise ValueError(
                f"map shape {map_shape} must be divisible by 16 (four 2x upsamplings)"
            )
        self.map_shape = (r, c)
        self.seed_shape = (32, r // 16, c // 16)
        self.fc = nn.Sequential(
            nn.Linear(latent, 1024), _act(), nn.Linear(1024, math.prod(self.seed_shape)), _act()
        )
        chans = (32, 32, 32, 16, 16, 1)
        convs = []
        for i, (a, b) in enumerate(zip(chans[:-1], chans[1:], strict=True)):
            block: list[nn.Module] = (
                [] if i == 0 else [nn.Upsample(scale_factor=2, mode="nearest")]
            )
            block.append(nn.Conv2d(a, b, 3, stride=1, padding=1))
            if i < len(chans) - 2:
                block.append(_act())
            convs += block
        self.convs = nn.Sequential(*convs)
        self.sigmoid_output = bool(sigmoid_output)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        # channels-last: oneDNN's convolutions on 16-32 channels run ~1.7x faster on CPU in that
        # layout
        h = self.fc(z).view(-1, *self.seed_shape).contiguous(memory_format=torch.channels_last)
        out = self.convs(h)
        return torch.sigmoid(out) if self.sigmoid_output else out


class VAE(nn.Module):
    """Encoder + one or two decoders.  ``decoders`` maps target name ("rd" / "ra") to a decoder."""

    def __init__(self, kind: str, encoder: nn.Module, decoders: dict[str, MapDecoder]) -> None:
        super().__init__()
        self.kind = kind
        self.encoder = encoder
        self.decoders = nn.ModuleDict(decoders)

    def forward(self, x: torch.Tensor, sample: bool = True):
        """-> (reconstructions {target: (N, 1, R, C)}, mean, std)."""
        mean, std = self.encoder(x)
        z = mean + std * torch.randn_like(std) if sample else mean
        return {name: dec(z) for name, dec in self.decoders.items()}, mean, std


def kl_per_dim(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, std^2) || N(0, 1)) per latent dimension, nats, shape of ``mean``."""
    return 0.5 * (mean**2 + std**2 - 1.0) - torch.log(std)


def shapes_for(kind: str, config) -> dict:
    """Input and target shapes of a kind for a radar config (also stored in the weights
    metadata)."""
    from radar_repr_ros.models.paths import check_kind

    check_kind(kind)
    rd = (config.num_samples, config.num_chirps)
    ra = (config.num_samples, config.num_angle_bins)
    if kind == "rd":
        return {"input": (1,) + rd, "targets": {"rd": rd}}
    if kind == "ra":
        return {"input": (1,) + ra, "targets": {"ra": ra}}
    if kind == "rd_ra":
        if rd != ra:
            raise ValueError(
                f"kind rd_ra stacks the RD {rd} and RA {ra} maps as two channels: the config "
                "needs num_chirps == num_angle_bins"
            )
        return {"input": (2,) + rd, "targets": {"rd": rd, "ra": ra}}
    return {"input": (2, config.num_virtual, config.num_samples), "targets": {"ra": ra, "rd": rd}}


def build_encoder(kind: str, config, latent: int = LATENT) -> nn.Module:
    from radar_repr_ros.rows import MAP_INPUTS

    shp = shapes_for(kind, config)
    if MAP_INPUTS[kind]:
        return MapEncoder(shp["input"][1:], latent, channels=shp["input"][0])
    return ChirpEncoder(shp["input"], latent)


def build_vae(kind: str, config, latent: int = LATENT) -> VAE:
    """The VAE of ``kind`` for ``config``; decoders: RD without output activation, RA sigmoid."""
    shp = shapes_for(kind, config)
    decoders = {
        name: MapDecoder(shape, sigmoid_output=(name == "ra"), latent=latent)
        for name, shape in shp["targets"].items()
    }
    return VAE(kind, build_encoder(kind, config, latent), decoders)
