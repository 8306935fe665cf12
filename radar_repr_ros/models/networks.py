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
* Keypoint bottleneck (ours, ``architecture={"keypoints": K}``, 0 = the paper's networks): K of
  the 32 latent means are the (range, angle) coordinates of a spatial soft-argmax over the RA
  map (:class:`SoftArgmaxKeypoints`), and the RA decoder draws a Gaussian blob at each of them
  (:class:`KeypointRenderer`).  Why: a 32-d bottleneck trained to reconstruct a 256 x 128 map
  keeps the range ridge of the corner reflector but not where along it the point lies; a
  convolutional decoder is poor at turning coordinates into a position (the CoordConv
  finding), so we give the latent explicit coordinates and the decoder a renderer (deep spatial
  autoencoders, Finn et al. 2016).  Trained by reconstruction alone; no labels.

Choices the paper leaves open are marked ``OPEN:`` next to the layer they affect.  Shapes are
derived from the radar configuration (``R = num_samples`` range bins, ``D = num_chirps`` Doppler
bins, ``A = num_angle_bins`` angle bins, ``V = num_virtual``, ``S = num_samples``), so tests run
the same architecture on tiny configurations; for Table I the flattened encoder features are
32 x 16 x 8 = 4096, exactly the decoder's "linear 4096".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from radar_repr_ros.models.inputs import shapes_for  # torch-free (the ONNX load checks them)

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
    """Linear to ``n_means + latent``: ``n_means`` means (no activation; default all
    ``latent``) and ``latent`` softplus standard deviations.  With ``n_means < latent`` the
    remaining means come from elsewhere (the keypoint coordinates)."""

    def __init__(self, in_features: int, latent: int = LATENT, n_means: int | None = None) -> None:
        super().__init__()
        self.latent = latent
        self.n_means = latent if n_means is None else int(n_means)
        self.linear = nn.Linear(in_features, self.n_means + latent)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.linear(h)
        mean, pre = out[:, : self.n_means], out[:, self.n_means :]
        return mean, F.softplus(pre) + MIN_STD


#: Keypoints lie at least this far apart in range, m (:class:`SoftArgmaxKeypoints`): about three
#: range bins, the half-width of a point target's range response in the Capon map.
KEYPOINT_SEPARATION_M = 0.25


def _grid(n: int) -> torch.Tensor:
    """Bin centres of an axis of ``n`` bins in normalised coordinates, -1 (first) .. +1 (last)."""
    return torch.linspace(-1.0, 1.0, n) if n > 1 else torch.zeros(1)


class SoftArgmaxKeypoints(nn.Module):
    """Spatial soft-argmax: (N, channels, R, A) scaled maps -> (N, 2K) keypoint coordinates,
    (range, angle) per keypoint, each in [-1, 1] (bin ``i`` of ``n`` at ``-1 + 2 i / (n - 1)``).

    Heatmap ``k``: ``beta_k x RA + conv_k(maps)`` (two 3x3 convolutions, 8 channels, at full
    resolution), range bins below the gate masked out, softmax over all cells; the keypoint is
    the softmax-weighted mean cell.  Keypoints are taken in turn, and each one's heatmap also
    masks the range bins within :data:`KEYPOINT_SEPARATION_M` of the keypoints before it, so K
    keypoints are K scatterers at distinct ranges (a floor or wall echo cannot take them all).

    OPEN (initialisation): ``beta`` starts at 30 and the
    convolution's output near 0, so each keypoint starts as an intensity-weighted argmax of the
    RA map (on the 0..1 scale a cell 0.1 brighter weighs e^3 = 20x more) and training moves it to
    where the reconstruction needs it.
    """

    def __init__(
        self,
        channels: int,
        keypoints: int,
        map_shape: tuple[int, int],
        ra_channel: int,
        gate_bins: int = 0,
        init_beta: float = 30.0,
        separation_bins: float = 0.0,
    ) -> None:
        super().__init__()
        if keypoints < 1:
            raise ValueError(f"keypoints must be >= 1, got {keypoints}")
        r, a = map_shape
        if not 0 <= gate_bins < r:
            raise ValueError(f"gate_bins must be in [0, {r}), got {gate_bins}")
        self.keypoints = int(keypoints)
        self.ra_channel = int(ra_channel)
        # the separation in normalised range units (one bin = 2 / (R - 1))
        self.separation = float(separation_bins) * 2.0 / max(r - 1, 1)
        self.conv = nn.Sequential(
            nn.Conv2d(channels, 8, 3, padding=1), _act(), nn.Conv2d(8, keypoints, 3, padding=1)
        )
        with torch.no_grad():
            self.conv[-1].weight.mul_(1e-2)
            self.conv[-1].bias.zero_()
        self.log_beta = nn.Parameter(torch.full((keypoints,), math.log(init_beta)))
        rows, cols = torch.meshgrid(_grid(r), _grid(a), indexing="ij")
        # derived from the config, not learned: kept out of the state dict
        self.register_buffer("rows", rows.reshape(-1), persistent=False)
        self.register_buffer("cols", cols.reshape(-1), persistent=False)
        mask = torch.zeros(r, a)
        mask[:gate_bins] = -1e4  # the TX-RX leakage below the gate is never the target
        self.register_buffer("mask", mask.reshape(-1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ra = x[:, self.ra_channel : self.ra_channel + 1]
        logits = self.log_beta.exp().view(1, -1, 1, 1) * ra + self.conv(x)
        logits = logits.reshape(x.shape[0], self.keypoints, -1) + self.mask
        coords = []
        for k in range(self.keypoints):
            lk = logits[:, k]  # (N, R*A)
            for r_prev, _a_prev in coords:
                # the earlier keypoint's ranges are taken (its position is not trained through
                # this mask: detached)
                near = (self.rows - r_prev.detach().unsqueeze(1)).abs() <= self.separation
                lk = lk.masked_fill(near, -1e4)
            w = torch.softmax(lk, dim=-1)
            coords.append((w @ self.rows, w @ self.cols))
        return torch.stack([c for rc in coords for c in rc], dim=1)  # (N, 2K): r0, a0, r1, ...


class KeypointRenderer(nn.Module):
    """Draws K Gaussian blobs at the keypoint coordinates (the last 2K latent values): (N, 32)
    -> (N, 1, R, A), added to the RA decoder's output before its sigmoid.

    Each blob's height is ``softplus(linear(z))`` (so the latent says how bright the point is);
    its widths are learned, one per axis, and start at the corner reflector's footprint in the
    Capon map (a 5 x 9 cell patch: sigma 1.2 range bins, 2.2 angle bins).  OPEN: the initial
    height, 2 in logit units (about the step from the range ridge, 0.3, to the peak, 0.75).
    """

    def __init__(self, keypoints: int, map_shape: tuple[int, int], latent: int = LATENT) -> None:
        super().__init__()
        r, a = map_shape
        self.keypoints = int(keypoints)
        self.height = nn.Linear(latent, keypoints)
        with torch.no_grad():
            self.height.weight.zero_()
            self.height.bias.fill_(math.log(math.expm1(2.0)))
        # widths in normalised units (one bin = 2 / (n - 1))
        sigma = torch.tensor([1.2 * 2 / max(r - 1, 1), 2.2 * 2 / max(a - 1, 1)])
        self.log_sigma = nn.Parameter(sigma.log())
        self.register_buffer("rows", _grid(r).view(1, 1, r, 1), persistent=False)
        self.register_buffer("cols", _grid(a).view(1, 1, 1, a), persistent=False)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        n, k = z.shape[0], self.keypoints
        coords = z[:, -2 * k :].reshape(n, k, 2)
        sr, sa = self.log_sigma.exp()
        dr = (self.rows - coords[:, :, 0].view(n, k, 1, 1)) / sr
        da = (self.cols - coords[:, :, 1].view(n, k, 1, 1)) / sa
        blobs = torch.exp(-0.5 * (dr * dr + da * da))  # (N, K, R, A)
        height = F.softplus(self.height(z)).view(n, k, 1, 1)
        return (height * blobs).sum(1, keepdim=True)


class MapEncoder(nn.Module):
    """RD / RA encoder: (N, channels, R, C) maps in (0, 1) -> mean, std (N, 32) each
    (``channels`` 1, or 2 for "rd_ra": RD and RA stacked).

    OPEN: "downsampling" is done by the convolutions themselves, each with stride 2 (padding 1),
    halving both axes four times (256 x 128 -> 16 x 8); no pooling layers, no normalization layers.
    """

    def __init__(
        self,
        map_shape: tuple[int, int],
        latent: int = LATENT,
        channels: int = 1,
        keypoints: int = 0,
        ra_channel: int = 0,
        gate_bins: int = 0,
        separation_bins: float = 0.0,
    ) -> None:
        super().__init__()
        self.features, self.feature_shape = conv_stack(
            (channels, 16, 16, 32, 32), [(2, 2)] * 4, map_shape
        )
        self.fc = nn.Sequential(
            nn.Flatten(), nn.Linear(math.prod(self.feature_shape), 1024), _act()
        )
        self.head = GaussianHead(1024, latent, n_means=latent - 2 * keypoints)
        self.keypoints = (
            SoftArgmaxKeypoints(
                channels,
                keypoints,
                map_shape,
                ra_channel,
                gate_bins,
                separation_bins=separation_bins,
            )
            if keypoints
            else None
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, std = self.head(self.fc(self.features(x)))
        if self.keypoints is not None:  # the last 2K means: (range, angle) per keypoint
            mean = torch.cat([mean, self.keypoints(x)], dim=1)
        return mean, std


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
        self,
        map_shape: tuple[int, int],
        sigmoid_output: bool,
        latent: int = LATENT,
        keypoints: int = 0,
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
        self.renderer = KeypointRenderer(keypoints, (r, c), latent) if keypoints else None

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        # channels-last: oneDNN's convolutions on 16-32 channels run ~1.7x faster on CPU in that
        # layout
        h = self.fc(z).view(-1, *self.seed_shape).contiguous(memory_format=torch.channels_last)
        out = self.convs(h)
        if self.renderer is not None:
            out = out + self.renderer(z)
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


#: The paper's networks: no keypoints.
PAPER_ARCHITECTURE: dict = {"keypoints": 0}


def check_architecture(kind: str, architecture: Mapping[str, Any] | None) -> dict:
    """The architecture options of a kind, validated (None: the paper's).  Keys: ``keypoints``
    (int >= 0) and, with keypoints, ``gate_m`` (the range gate of the keypoint heatmap, m)."""
    from radar_repr_ros.rows import MAP_INPUTS

    arch = dict(PAPER_ARCHITECTURE if architecture is None else architecture)
    unknown = sorted(set(arch) - {"keypoints", "gate_m"})
    if unknown:
        raise ValueError(f"unknown architecture option(s) {unknown}")
    k = arch.get("keypoints", 0)
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= LATENT // 4:
        raise ValueError(f"architecture keypoints must be an integer 0..{LATENT // 4}, got {k!r}")
    if k and "ra" not in MAP_INPUTS.get(kind, ()):
        raise ValueError(f"keypoints need the RA map as input: kind {kind!r} does not read it")
    gate = float(arch.get("gate_m", 0.0))
    if not (math.isfinite(gate) and gate >= 0):
        raise ValueError(f"architecture gate_m must be a finite range >= 0 m, got {gate!r}")
    return {"keypoints": k, "gate_m": gate} if k else {"keypoints": 0}


def build_encoder(
    kind: str, config, latent: int = LATENT, architecture: Mapping[str, Any] | None = None
) -> nn.Module:
    from radar_repr_ros.rows import MAP_INPUTS

    arch = check_architecture(kind, architecture)
    shp = shapes_for(kind, config)
    if MAP_INPUTS[kind]:
        k = arch["keypoints"]
        return MapEncoder(
            shp["input"][1:],
            latent,
            channels=shp["input"][0],
            keypoints=k,
            ra_channel=MAP_INPUTS[kind].index("ra") if k else 0,
            gate_bins=math.ceil(arch.get("gate_m", 0.0) / config.range_resolution_m) if k else 0,
            separation_bins=KEYPOINT_SEPARATION_M / config.range_resolution_m,
        )
    return ChirpEncoder(shp["input"], latent)


def build_vae(
    kind: str, config, latent: int = LATENT, architecture: Mapping[str, Any] | None = None
) -> VAE:
    """The VAE of ``kind`` for ``config``; decoders: RD without output activation, RA sigmoid
    (with keypoints, the RA decoder also draws them)."""
    arch = check_architecture(kind, architecture)
    shp = shapes_for(kind, config)
    decoders = {
        name: MapDecoder(
            shape,
            sigmoid_output=(name == "ra"),
            latent=latent,
            keypoints=arch["keypoints"] if name == "ra" else 0,
        )
        for name, shape in shp["targets"].items()
    }
    return VAE(kind, build_encoder(kind, config, latent, arch), decoders)
