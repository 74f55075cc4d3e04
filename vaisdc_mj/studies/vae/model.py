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

from vaisdc_mj.controllers.decoder import CHECKPOINT_FORMAT, NumpyDecoder, read_checkpoint
from vaisdc_mj.model.errors import ConfigError

__all__ = ["VAEConfig", "train_vae", "save_checkpoint", "load_checkpoint", "NumpyDecoder", "CVAE"]

_FORMAT = CHECKPOINT_FORMAT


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
        patience: Early stopping: end when the validation loss has not improved for this
            many epochs and keep the best epoch's weights (None: every epoch, the paper's).
        model: ``"cvae"`` (the paper's conditional VAE) or ``"mlp"``: its decoder alone,
            a deterministic regressor of the sequence on the condition (do-mpc's
            approximate MPC), the reference that judges "learning the MPC" apart from
            "the VAE".
    """

    latent: int = 2
    hidden: int = 64
    beta: float = 1e-3
    lr: float = 1e-3
    batch: int = 64
    epochs: int = 200
    seed: int = 0
    model: str = "cvae"
    patience: int | None = None

    def __post_init__(self) -> None:
        p = self.patience
        if p is not None and (isinstance(p, bool) or not isinstance(p, int) or p < 1):
            raise ConfigError(f"vae.patience={p!r}; expected an integer >= 1 or None")
        if self.model not in ("cvae", "mlp"):
            raise ConfigError(f"vae.model={self.model!r}; expected cvae or mlp")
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

    class _MLP(nn.Module):
        # The decoder without a latent: the same layers, the same state-dict names.
        def __init__(self) -> None:
            super().__init__()
            h = cfg.hidden
            self.dec = nn.Sequential(
                nn.Linear(n_c, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, n_u)
            )

        def forward(self, u, c):
            zero = torch.zeros((c.shape[0], 1), dtype=c.dtype)
            return self.dec(c), zero, zero

    return _MLP() if cfg.model == "mlp" else _CVAE()


def _loss(torch, out, target, mu, logvar, beta):
    mse = torch.mean((out - target) ** 2)
    kl = -0.5 * torch.mean(torch.sum(1 + logvar - mu**2 - logvar.exp(), dim=1))
    return mse + beta * kl, mse, kl


def train_vae(dataset, cfg: VAEConfig, progress=None) -> dict[str, Any]:
    """Train on ``dataset`` (a `Dataset`); return the checkpoint dict.

    Long: the training loop with its validation, early stop and checkpoint.
    """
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
    best, best_epoch, best_state = float("inf"), 0, None
    beta = 0.0 if cfg.model == "mlp" else cfg.beta
    U_val, C_val = U[torch.as_tensor(va_idx)], C[torch.as_tensor(va_idx)]
    for epoch in range(cfg.epochs):
        model.train()
        perm = torch.as_tensor(rng.permutation(tr_idx))
        # The epoch's order gathered once; each batch is then a slice of it (the same values
        # as gathering each batch, a third of the copies).
        U_ep, C_ep = U[perm], C[perm]
        total, count = 0.0, 0
        for i in range(0, len(perm), cfg.batch):
            ub, cb = U_ep[i : i + cfg.batch], C_ep[i : i + cfg.batch]
            out, mu, logvar = model(ub, cb)
            loss, _, _ = _loss(torch, out, ub, mu, logvar, beta)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(ub)
            count += len(ub)
        model.eval()
        with torch.no_grad():
            out, mu, logvar = model(U_val, C_val)
            vloss, vmse, _ = _loss(torch, out, U_val, mu, logvar, beta)
        history["train"].append(total / max(count, 1))
        history["val"].append(float(vloss))
        history["val_mse"].append(float(vmse))
        if progress:
            progress(epoch + 1, cfg.epochs, history["train"][-1], history["val"][-1])
        if cfg.patience is not None:
            if history["val"][-1] < best:
                best, best_epoch = history["val"][-1], epoch + 1
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            elif epoch + 1 - best_epoch >= cfg.patience:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    history["best_epoch"] = best_epoch if cfg.patience is not None else len(history["val"])
    from vaisdc_mj.model.provenance import versions

    return {
        "format": _FORMAT,
        "config": asdict(cfg),
        "shapes": {"n_u": int(u.shape[1]), "n_c": int(c.shape[1])},
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "norm": {"c_mean": c_mean, "c_std": c_std, "u_mean": u_mean, "u_std": u_std},
        "dataset_hash": dataset.content_hash,
        "dataset_config": dataset.config["config"],
        "history": history,
        "versions": versions(),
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
    ckpt = read_checkpoint(path)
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
