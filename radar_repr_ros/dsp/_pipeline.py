"""Buffer-owning RD + Capon RA pipeline of :class:`radar_repr_ros.dsp.RadarDSP` (torch backend).

Why a separate path from :func:`radar_repr_ros.dsp.capon.range_doppler_azimuth_maps`'s old
batch-wide code: that one allocated every intermediate for the whole batch (16 frames = 64 MiB
of fresh pages per call: ~3,600 minor page faults per frame) and widened the range FFT to
complex128 for a float64 16x16 Gram.  Here:

* the batch is processed **frame by frame** through buffers allocated once per object (2 MiB
  each, they stay in the L2/L3 cache), so the cost per frame does not grow with N;
* per frame: range window (one multiply into a buffer), MKL range FFT along fast time
  ``(C, V, S)``; one blocked 2-D transpose to ``(S, C*V)``, the layout in which every range
  bin's snapshot matrix ``(C, 2V)`` (real view) is row-major: the real 16x16 Gram
  ``M = F^T F`` in **float32** is one ``bmm`` over the frame's 256 bins; the RD map applies
  the Doppler window while permuting that to ``(S, V, C)`` and runs a chirp-contiguous FFT
  (MKL's strided FFT on ``(C, V, S)`` costs 2.5x more), |.| and the sum over V land in the RD
  layout ``(S, C)`` directly;
* once per batch: ``M`` -> the unitary-transformed forward-backward covariance
  ``Re(Q^H R Q)`` (one float32 GEMM with the fixed map of ``capon._gram16_map``), then
  float64 loading, batched Gauss-Jordan inverse and quadratic form (``capon._capon_power``,
  the same code as every other path).

Precision: the float32 Gram is only used where the loaded covariance is well conditioned,
``diagonal_loading >= FLOAT32_MIN_LOADING`` (cond <= V / delta + 1; the default 1e-2 gives
<= 801): measured <= 6e-5 relative to the float64 path on the test and bench scenes (a 55 dB
target included; the test bound is 1e-4, ``test/test_dsp_processor.py``).  Below that (e.g.
loading 0, the OpenRadar cross-check) and for the other Capon options, the float64 path of
``capon.py`` is used unchanged.
"""
from __future__ import annotations

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

__all__ = ["TorchMapsPipeline", "FLOAT32_MIN_LOADING", "fast_path_applies"]

#: Smallest diagonal loading for which the float32 Gram is used (see module docstring).
FLOAT32_MIN_LOADING = 1e-3


def fast_path_applies(config: RadarConfig, options: dict) -> bool:
    """True when the float32 pipeline computes these Capon options (FB on an even array, no
    Doppler compensation, no clutter removal, loading >= FLOAT32_MIN_LOADING)."""
    return (bool(options.get("forward_backward", True)) and config.num_virtual % 2 == 0
            and not options.get("doppler_compensation", False)
            and not options.get("clutter_removal", False)
            and float(options.get("diagonal_loading", 1e-2)) >= FLOAT32_MIN_LOADING)


class TorchMapsPipeline:
    """RD (float32 ``(N, S, C)``) and Capon RA (float32 ``(N, S, A)``) of complex64 cubes
    ``(N, C, V, S)``, with every per-frame buffer owned and reused.  Not thread-safe: one
    pipeline per thread (a :class:`RadarDSP` holds one)."""

    def __init__(self, config: RadarConfig, w_range: np.ndarray, w_doppler: np.ndarray,
                 diagonal_loading: float) -> None:
        from radar_repr_ros.dsp import _torch_backend as tb
        from radar_repr_ros.dsp.capon import _gram16_map, _qf_weights_real
        torch = tb._torch()
        self.torch = torch
        self.config = config
        c, v, s = config.cube_shape
        self.shape = (c, v, s)
        self.loading = float(diagonal_loading)
        self.wr = torch.from_numpy(np.array(w_range, dtype=np.float32))
        self.wd_c = torch.from_numpy(np.array(w_doppler, dtype=np.float32))  # (C,)
        self.w2 = torch.from_numpy(  # (C, 1, S): both windows, for the RD-only path
            np.multiply.outer(np.asarray(w_doppler, np.float64), np.asarray(w_range, np.float64)
                              )[:, None, :].astype(np.float32))
        self.acc = np.empty((c, s), dtype=np.float32)
        # per-frame buffers (complex64 2 MiB each, float32 1 MiB)
        self.wr_np = self.wr.numpy()
        self.bw = torch.empty((c, v, s), dtype=torch.complex64)
        self.bw_np = self.bw.numpy()
        self.bd = torch.empty((s, v, c), dtype=torch.complex64)
        self.ysc = torch.empty((s, c * v), dtype=torch.complex64)
        self.mag = np.empty((s, v, c), dtype=np.float32)
        # batch buffers, grown on demand
        self.gram = torch.empty((0, 4 * v * v), dtype=torch.float32)
        self.ykcv = torch.empty((0, c, v), dtype=torch.complex64)
        # M (B, (2V)^2) -> Re(Q^H R Q) (B, V^2): the folded upper-triangle map, unfolded onto
        # both symmetric entries (half each) so that the GEMM reads M as stored.
        k_upper, upper = _gram16_map(v, c, True)
        n2 = 2 * v
        iu, ju = np.divmod(np.asarray(upper), n2)
        kfull = np.zeros((v * v, n2 * n2))
        half = np.where(iu != ju, 0.5, 1.0)
        kfull[:, iu * n2 + ju] += k_upper * half
        kfull[:, ju * n2 + iu] += np.where(iu != ju, 1.0, 0.0) * k_upper * half
        self.kmap_t = torch.from_numpy(np.ascontiguousarray(kfull.T).astype(np.float32))
        self.weights = _qf_weights_real(config)

    def _grow(self, n: int) -> None:
        s = self.shape[2]
        if self.gram.shape[0] < n * s:
            self.gram = self.torch.empty((n * s, self.gram.shape[1]), dtype=self.torch.float32)

    def _range_fft(self, xi: np.ndarray):
        """Windowed range FFT of one cube (C, V, S) -> torch (C, V, S) (MKL, new tensor)."""
        torch = self.torch
        if xi.flags.writeable and all(st >= 0 for st in xi.strides):
            torch.mul(torch.from_numpy(xi), self.wr, out=self.bw)
        else:  # torch cannot wrap read-only (bag buffer) or negatively strided arrays
            np.multiply(xi, self.wr_np, out=self.bw_np)
        return torch.fft.fft(self.bw, dim=-1)

    def _transpose(self, y) -> None:
        """Range FFT (C, V, S) -> ``self.ysc`` (S, C*V): one blocked 2-D transpose, the layout
        in which a range bin's snapshots (C, V) are row-major (Capon) and its antenna rows
        are one small permute away from chirp-contiguous (Doppler FFT)."""
        c, v, s = self.shape
        self.ysc.copy_(y.view(c * v, s).T)

    def _rd(self, out: np.ndarray) -> None:
        """RD map (S, C) of ``self.ysc`` into ``out``: the Doppler window (with fftshift and
        1/V) applied while permuting to (S, V, C), a contiguous FFT along chirps, then |.|
        and the sum over V, both contiguous passes that land in the RD layout."""
        c, v, s = self.shape
        self.torch.mul(self.ysc.view(s, c, v).permute(0, 2, 1), self.wd_c, out=self.bd)
        z = self.torch.fft.fft(self.bd, dim=-1)
        np.abs(z.numpy(), out=self.mag)
        np.sum(self.mag, axis=1, out=out)

    def _rd_only(self, xi: np.ndarray, out: np.ndarray) -> None:
        """RD map (S, C) of one cube without the Capon layout: both windows in one multiply,
        one MKL 2-D FFT over (chirps, samples), |.| and the sum over V (2.4x cheaper than the
        transposed path when no covariance is needed)."""
        torch = self.torch
        c, v, s = self.shape
        if xi.flags.writeable and all(st >= 0 for st in xi.strides):
            torch.mul(torch.from_numpy(xi), self.w2, out=self.bw)
        else:
            np.multiply(xi, self.w2.numpy(), out=self.bw_np)
        z = torch.fft.fft2(self.bw, dim=(0, 2))
        zv = z.permute(1, 0, 2)  # MKL's output is antenna-major: (V, C, S) contiguous
        if not zv.is_contiguous():  # pragma: no cover - other torch versions
            zv = zv.contiguous()
        mag = self.mag.reshape(v, c, s)
        np.abs(zv.numpy(), out=mag)
        np.sum(mag, axis=0, out=self.acc)
        np.copyto(out, self.acc.T)

    def _gram(self, out) -> None:
        """16x16 float32 Gram ``F^T F`` of every range bin of ``self.ysc`` into ``out``
        (S, 2V, 2V), F the bin's real snapshot matrix (C, 2V): one bmm."""
        c, v, s = self.shape
        f = self.torch.view_as_real(self.ysc).view(s, c, 2 * v)
        self.torch.bmm(f.mT, f, out=out)

    def _power(self, gram, lead: tuple) -> np.ndarray:
        """Capon power (*lead, A) float32 from the Gram matrices (B, (2V)^2) float32."""
        from radar_repr_ros.dsp.capon import _capon_power
        v = self.shape[1]
        b = gram.shape[0]
        cov = self.torch.mm(gram, self.kmap_t).numpy()  # (B, V^2) float32
        m = np.empty((v, v, b), dtype=np.float64)
        np.copyto(m.reshape(v * v, b), cov.T)
        # torch's fused addcmul_ sweep is ~2x faster than numpy's from ~1000 bins (4 frames) up
        sweep = _torch_sweep if b >= 1024 else None
        return _capon_power(m, lead, self.weights, self.loading, self.config.num_angle_bins,
                            sweep=sweep)

    def run(self, x: np.ndarray, rd_out: np.ndarray | None) -> np.ndarray | None:
        """``x`` complex64 ``(N, C, V, S)`` (validated).  Writes the RD maps into ``rd_out``
        ``(N, S, C)`` float32 (skipped when None) and returns the Capon power ``(N, S, A)``
        float32 (None when ``rd_out`` is given and ``capon`` is False)."""
        return self.compute(x, rd_out, capon=True)

    def compute(self, x: np.ndarray, rd_out: np.ndarray | None, capon: bool) -> np.ndarray | None:
        n = x.shape[0]
        c, v, s = self.shape
        if capon:
            self._grow(n)
            gram = self.gram[:n * s].view(n, s, 2 * v, 2 * v)
        with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf: reported by the caller
            for i in range(n):
                if not capon:
                    self._rd_only(x[i], rd_out[i])
                    continue
                self._transpose(self._range_fft(x[i]))
                if capon:
                    self._gram(gram[i])
                if rd_out is not None:
                    self._rd(rd_out[i])
        if not capon:
            return None
        return self._power(gram.view(n * s, -1), (n, s))

    def capon_from_range_fft(self, y: np.ndarray) -> np.ndarray:
        """Capon power from a numpy range FFT ``(..., K, V, C)`` complex64 (the public layout
        of ``range_fft``) -> float32 ``(..., K, A)``."""
        torch = self.torch
        c, v = self.shape[0], self.shape[1]
        lead = y.shape[:-2]
        yb = y.reshape(-1, v, c)
        b = yb.shape[0]
        self._grow((b + self.shape[2] - 1) // self.shape[2])
        gram = self.gram[:b]
        if self.ykcv.shape[0] < b:
            self.ykcv = torch.empty((b, c, v), dtype=torch.complex64)
        dst = self.ykcv[:b]
        if yb.flags.writeable and all(st >= 0 for st in yb.strides) and yb.strides[-1] == 8:
            # (K, C, V): snapshots row-major; moved as float64 (same 8 bytes per element):
            # torch's strided float64 copy is ~25 % faster than its complex64 one
            src = torch.from_numpy(yb.view(np.float64)).transpose(1, 2)
            dst.view(torch.float64).copy_(src)
        else:  # torch cannot wrap read-only or negatively strided arrays
            np.copyto(dst.numpy(), yb.transpose(0, 2, 1))
        f = torch.view_as_real(dst).view(b, c, 2 * v)
        torch.bmm(f.mT, f, out=gram.view(b, 2 * v, 2 * v))
        return self._power(gram, tuple(lead))


def _torch_sweep(m: np.ndarray) -> None:
    """:func:`radar_repr_ros.dsp.capon._inverse_sweep` with torch's fused ``addcmul_`` (one
    pass per pivot instead of numpy's product + subtraction), in place on ``m`` (V, V, B)."""
    from radar_repr_ros.dsp import _torch_backend as tb
    torch = tb._torch()
    t = torch.from_numpy(m)
    n = t.shape[0]
    for p in range(n):
        piv = 1.0 / t[p, p]
        row = t[p] * piv
        col = t[:, p].clone()
        t.addcmul_(col[:, None], row[None, :], value=-1.0)
        t[p, :] = row
        torch.mul(col, -piv, out=t[:, p])
        t[p, p] = piv
