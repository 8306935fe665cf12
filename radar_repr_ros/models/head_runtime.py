"""The task heads at inference time, in numpy: no torch in the process that runs them.

The heads (:class:`radar_repr_ros.models.heads.TaskHead`, trained with torch) are three small
linear layers with LeakyReLU between them and the standardization on either side; that is all
inference needs, so ``task_node`` and ``radar-repr evaluate`` both run this one implementation,
and the task node leaves torch (~190 MB of RSS) out of its process.  torch remains the
training path (autograd); a test checks that both give the same numbers.

``load_heads(kind, path) -> Heads``; ``Heads.predict(mean (N, latent)) -> {task: (N,) float64}``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from radar_repr_ros.models.paths import check_kind, weights_path
from radar_repr_ros.models.weights import WeightsError, check_names, read_weights

#: the linear layers of a head's MLP, in order (``HeadMLP.net`` indices 0, 2, 4)
LAYERS = ("mlp.net.0", "mlp.net.2", "mlp.net.4")
#: HeadMLP's LeakyReLU slope
NEGATIVE_SLOPE = np.float32(0.01)
BUFFERS = ("x_mean", "x_std", "y_mean", "y_std")


def head_tensor_names(task: str) -> list[str]:
    """The stored tensor names of one task's head."""
    prefix = f"heads.{task}."
    return [prefix + f"{layer}.{p}" for layer in LAYERS for p in ("weight", "bias")] + [
        prefix + b for b in BUFFERS
    ]


class Heads:
    """Fitted task heads: ``predict(mean (N, latent)) -> {task: (N,) float64}``, float32 math.

    ``tensors``: name -> float32 numpy array, exactly the names of :func:`head_tensor_names`
    for every task of ``meta["tasks"]`` (WeightsError otherwise, naming the file)."""

    def __init__(self, kind: str, tensors: Mapping[str, np.ndarray], meta: dict, path: str):
        self.kind = kind
        self.meta = meta
        self.path = path
        self.tasks = tuple(meta["tasks"])
        self.latent = int(meta.get("latent", 32))
        self.encoder_id = meta.get("encoder_id", "")
        check_names(
            [n for t in self.tasks for n in head_tensor_names(t)], tensors, path, "the heads"
        )
        self._params = {t: self._task_params(t, tensors) for t in self.tasks}

    def _task_params(self, task: str, tensors: Mapping[str, np.ndarray]) -> dict:
        def get(name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
            a = np.ascontiguousarray(tensors[f"heads.{task}.{name}"], np.float32)
            if shape == () and a.shape == (1,):
                a = a.reshape(())  # safetensors' numpy reader hands scalars back as (1,)
            if shape is not None and a.shape != shape:
                raise WeightsError(
                    f"weights file {self.path}: tensor heads.{task}.{name} has shape "
                    f"{a.shape}, the heads need {shape}"
                )
            return a

        w0 = get("mlp.net.0.weight")
        hidden = w0.shape[0] if w0.ndim == 2 else -1
        layers = [
            (get("mlp.net.0.weight", (hidden, self.latent)), get("mlp.net.0.bias", (hidden,))),
            (get("mlp.net.2.weight", (hidden, hidden)), get("mlp.net.2.bias", (hidden,))),
            (get("mlp.net.4.weight", (1, hidden)), get("mlp.net.4.bias", (1,))),
        ]
        return {
            # transposed once, so that a row times a weight matrix is a plain matmul
            "layers": [(np.ascontiguousarray(w.T), b) for w, b in layers],
            "x_mean": get("x_mean", (self.latent,)),
            "x_std": get("x_std", (self.latent,)),
            "y_mean": get("y_mean", ()),
            "y_std": get("y_std", ()),
        }

    @staticmethod
    def _forward(p: dict, z: np.ndarray) -> np.ndarray:
        """One head on latents ``z`` (n, latent) float32 -> (n,) float32."""
        h = (z - p["x_mean"]) / p["x_std"]
        (w0, b0), (w1, b1), (w2, b2) = p["layers"]
        h = h @ w0 + b0
        h = np.where(h > 0, h, h * NEGATIVE_SLOPE)
        h = h @ w1 + b1
        h = np.where(h > 0, h, h * NEGATIVE_SLOPE)
        return (h @ w2 + b2)[:, 0] * p["y_std"] + p["y_mean"]

    def predict(self, mean: np.ndarray) -> dict[str, np.ndarray]:
        z = np.ascontiguousarray(mean, np.float32)
        if z.ndim != 2 or z.shape[1] != self.latent:
            raise ValueError(f"heads need latents of shape (N, {self.latent}), got {z.shape}")
        # one latent at a time, as the task node sees them: BLAS picks other kernels for other
        # batch sizes, and the offline numbers must equal the live ones bit for bit
        return {
            t: np.array([self._forward(p, z[i : i + 1])[0] for i in range(len(z))], np.float64)
            for t, p in self._params.items()
        }


def load_heads(kind: str, path=None) -> Heads:
    """Task heads of ``kind`` from ``path`` (None: the shipped default), without torch."""
    check_kind(kind)
    p = Path(path) if path is not None else weights_path(kind, "heads")
    tensors, meta = read_weights(p, kind=kind, part="heads", framework="numpy")
    tasks = meta.get("tasks")
    if not isinstance(tasks, list) or not tasks:
        raise WeightsError(f"weights file {p} lists no tasks")
    return Heads(kind, tensors, meta, str(p))
