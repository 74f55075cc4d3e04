"""The conditional VAE (torch, CPU), its training, checkpoints and a numpy decoder.

As the paper specifies (section 3.5): latent dimension 2, encoder and decoder
of two fully connected ReLU layers, loss ``MSE + beta * KL`` (eq. 17-19 with
the KL of eq. 18 corrected: ``-1/2 sum(1 + log s^2 - mu^2 - s^2)``), Adam at
1e-3, batch 64, 200 epochs. Conditional: the encoder sees the sequence and the
condition, the decoder the latent and the condition, so at the prior mean the
decoder proposes the sequence for an observation. Inputs and targets are
standardised with the training set's statistics, stored in the checkpoint.
Seeded, single-threaded and deterministic.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.errors import ConfigError

__all__ = ["VAEConfig", "train_vae", "save_checkpoint", "load_checkpoint", "NumpyDecoder", "CVAE"]

_FORMAT = "vaisdc-mj-cvae-1"


@dataclass(frozen=True)
class VAEConfig:
    """Hyperparameters (defaults: the paper's).

    Attributes:
        latent: Latent dimension.
        hidden: Width of the two hidden layers.
        beta: Weight of the KL term.
        lr: Adam learning rate.
        batch: Batch size.
        epochs: Training epochs.
        seed: Seed of initialisation and batching.
    """

    latent: int = 2
    hidden: int = 64
    beta: float = 1e-3
    lr: float = 1e-3
    batch: int = 64
    epochs: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("latent", "hidden", "batch", "epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"vae.{name}={v!r}; expected an integer >= 1")
        for name in ("beta", "lr"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and (name != "lr" or v > 0)):
                raise ConfigError(f"vae.{name}={v!r}; expected a number > 0")


def _torch():
    import torch

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    return torch


def CVAE(n_u: int, n_c: int, cfg: VAEConfig):  # noqa: N802 - a model factory, named like a class
    """The conditional VAE as a torch module."""
    torch = _torch()
    nn = torch.nn

    class _CVAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            h, k = cfg.hidden, cfg.latent
            self.enc = nn.Sequential(nn.Linear(n_u + n_c, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU())
            self.mu = nn.Linear(h, k)
            self.logvar = nn.Linear(h, k)
            self.dec = nn.Sequential(
                nn.Linear(k + n_c, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, n_u)
            )

        def forward(self, u, c):
            e = self.enc(torch.cat([u, c], dim=1))
            mu, logvar = self.mu(e), self.logvar(e)
            zlat = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)  # eq. 16
            return self.dec(torch.cat([zlat, c], dim=1)), mu, logvar

        def decode_mean(self, c):
            zlat = torch.zeros((c.shape[0], cfg.latent), dtype=c.dtype)
            return self.dec(torch.cat([zlat, c], dim=1))

    return _CVAE()


def _loss(torch, out, target, mu, logvar, beta):
    mse = torch.mean((out - target) ** 2)
    kl = -0.5 * torch.mean(torch.sum(1 + logvar - mu**2 - logvar.exp(), dim=1))
    return mse + beta * kl, mse, kl


def train_vae(dataset, cfg: VAEConfig, progress=None) -> dict[str, Any]:
    """Train on ``dataset`` (a `Dataset`); return the checkpoint dict."""
    torch = _torch()
    torch.manual_seed(cfg.seed)
    val = dataset.is_val
    c, u = dataset.condition.astype(np.float64), dataset.sequence.astype(np.float64)
    c_mean, c_std = c[~val].mean(0), c[~val].std(0) + 1e-9
    u_mean, u_std = u[~val].mean(0), u[~val].std(0) + 1e-9
    C = torch.tensor((c - c_mean) / c_std, dtype=torch.float32)
    U = torch.tensor((u - u_mean) / u_std, dtype=torch.float32)
    tr_idx = np.flatnonzero(~val)
    va_idx = np.flatnonzero(val)
    model = CVAE(u.shape[1], c.shape[1], cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    history = {"train": [], "val": [], "val_mse": []}
    for epoch in range(cfg.epochs):
        model.train()
        perm = rng.permutation(tr_idx)
        total, count = 0.0, 0
        for i in range(0, len(perm), cfg.batch):
            b = torch.as_tensor(perm[i : i + cfg.batch])
            out, mu, logvar = model(U[b], C[b])
            loss, _, _ = _loss(torch, out, U[b], mu, logvar, cfg.beta)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
            count += len(b)
        model.eval()
        with torch.no_grad():
            vb = torch.as_tensor(va_idx)
            out, mu, logvar = model(U[vb], C[vb])
            vloss, vmse, _ = _loss(torch, out, U[vb], mu, logvar, cfg.beta)
        history["train"].append(total / max(count, 1))
        history["val"].append(float(vloss))
        history["val_mse"].append(float(vmse))
        if progress:
            progress(epoch + 1, cfg.epochs, history["train"][-1], history["val"][-1])
    from vaisdc_mj.experiment import versions

    return {
        "format": _FORMAT,
        "config": asdict(cfg),
        "shapes": {"n_u": int(u.shape[1]), "n_c": int(c.shape[1])},
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "norm": {"c_mean": c_mean, "c_std": c_std, "u_mean": u_mean, "u_std": u_std},
        "dataset_hash": dataset.content_hash,
        "dataset_config": dataset.config["config"],
        "history": history,
        "versions": {**versions(), "torch": torch.__version__},
    }


def save_checkpoint(ckpt: dict[str, Any], path: Path) -> Path:
    """Write the checkpoint with a trailing SHA-256 of its bytes (detects corruption)."""
    torch = _torch()
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    data = buf.getvalue()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_bytes(data + hashlib.sha256(data).hexdigest().encode())
    tmp.replace(path)
    return path


def load_checkpoint(path: Path, *, dataset_hash: str | None = None) -> dict[str, Any]:
    """Load and check a checkpoint: integrity, format, config, shapes, dataset hash."""
    torch = _torch()
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} does not exist")
    raw = path.read_bytes()
    data, digest = raw[:-64], raw[-64:]
    if len(raw) < 64 or hashlib.sha256(data).hexdigest().encode() != digest:
        raise ConfigError(f"checkpoint {str(path)!r} is corrupted (checksum mismatch)")
    try:
        ckpt = torch.load(io.BytesIO(data), weights_only=False)
    except Exception as e:  # noqa: BLE001
        raise ConfigError(f"checkpoint {str(path)!r} cannot be read: {e}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != _FORMAT:
        raise ConfigError(f"checkpoint {str(path)!r} is not a {_FORMAT} checkpoint")
    try:
        cfg = VAEConfig(**ckpt["config"])
    except (TypeError, ConfigError) as e:
        raise ConfigError(f"checkpoint {str(path)!r} has a bad config: {e}") from None
    shapes = ckpt.get("shapes", {})
    model = CVAE(shapes.get("n_u", 0), shapes.get("n_c", 0), cfg)
    try:
        model.load_state_dict(ckpt["state_dict"])
    except (RuntimeError, KeyError) as e:
        msg = " ".join(str(e).split())[:200]
        raise ConfigError(f"checkpoint {str(path)!r} does not fit its config: {msg}") from None
    if dataset_hash is not None and ckpt.get("dataset_hash") != dataset_hash:
        trained = str(ckpt.get("dataset_hash", "?"))[:12]
        raise ConfigError(
            f"checkpoint {str(path)!r} was trained on dataset {trained}, not {dataset_hash[:12]}"
        )
    ckpt["model"] = model
    return ckpt


class NumpyDecoder:
    """The decoder at the prior mean, evaluated with numpy from the trained weights.

    torch's per-call overhead (about 25 us) dominates a network this small; numpy
    does it in a few microseconds.
    """

    def __init__(self, ckpt: dict[str, Any]) -> None:
        sd = {k: v.detach().numpy().astype(np.float64) for k, v in ckpt["state_dict"].items()}
        self.latent = int(ckpt["config"]["latent"])
        self.W = [sd["dec.0.weight"], sd["dec.2.weight"], sd["dec.4.weight"]]
        self.b = [sd["dec.0.bias"], sd["dec.2.bias"], sd["dec.4.bias"]]
        n = ckpt["norm"]
        self.c_mean, self.c_std = np.asarray(n["c_mean"]), np.asarray(n["c_std"])
        self.u_mean, self.u_std = np.asarray(n["u_mean"]), np.asarray(n["u_std"])
        # The latent enters at zero: only the condition's columns of the first layer matter.
        self._W0c = self.W[0][:, self.latent :] / self.c_std
        self._b0 = self.b[0] - self._W0c @ self.c_mean

        # Fold the output scaling into the last layer as well.
        self._W2 = self.W[2] * self.u_std[:, None]
        self._b2 = self.b[2] * self.u_std + self.u_mean

    def __call__(self, c: np.ndarray) -> np.ndarray:
        """The proposed sequence (unstandardised) for condition ``c`` (6,)."""
        h = self._W0c @ c + self._b0
        h = self.W[1] @ np.maximum(h, 0.0, out=h) + self.b[1]
        return self._W2 @ np.maximum(h, 0.0, out=h) + self._b2

    def batch(self, C: np.ndarray) -> np.ndarray:
        """`__call__` for many conditions (n, 6) at once."""
        h = np.maximum(C @ self._W0c.T + self._b0, 0.0)
        h = np.maximum(h @ self.W[1].T + self.b[1], 0.0)
        return h @ self._W2.T + self._b2
