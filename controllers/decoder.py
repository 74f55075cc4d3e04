"""The trained VAE's decoder as the controller uses it: read a checkpoint, evaluate in numpy.

Training lives in `vaisdc_mj.studies.vae.model` (torch); a controller needs only the
decoder's weights and the standardisation, so reading a checkpoint sits here,
below the training code, and the controller never reaches up to it.
"""

from __future__ import annotations

import functools
import hashlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from vaisdc_mj.model.errors import ConfigError

__all__ = ["CHECKPOINT_FORMAT", "read_checkpoint", "NumpyDecoder", "load_decoder"]

#: Format tag written into every checkpoint by `vaisdc_mj.studies.vae.model.train_vae`.
CHECKPOINT_FORMAT = "vaisdc-mj-cvae-1"


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint and check its integrity (trailing SHA-256) and format tag."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} does not exist")
    raw = path.read_bytes()
    data, digest = raw[:-64], raw[-64:]
    if len(raw) < 64 or hashlib.sha256(data).hexdigest().encode() != digest:
        raise ConfigError(f"checkpoint {str(path)!r} is corrupted (checksum mismatch)")
    try:
        ckpt = torch.load(io.BytesIO(data), weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"checkpoint {str(path)!r} cannot be read: {e}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"checkpoint {str(path)!r} is not a {CHECKPOINT_FORMAT} checkpoint")
    return ckpt


class NumpyDecoder:
    """The decoder at the prior mean, evaluated with numpy from the trained weights.

    torch's per-call overhead dominates a network this small; numpy evaluates it
    in a few microseconds.
    """

    def __init__(self, ckpt: dict[str, Any]) -> None:
        try:
            sd = {k: v.detach().numpy().astype(np.float64) for k, v in ckpt["state_dict"].items()}
            mlp = ckpt["config"].get("model", "cvae") == "mlp"
            self.latent = 0 if mlp else int(ckpt["config"]["latent"])
            self.W = [sd["dec.0.weight"], sd["dec.2.weight"], sd["dec.4.weight"]]
            self.b = [sd["dec.0.bias"], sd["dec.2.bias"], sd["dec.4.bias"]]
            n = ckpt["norm"]
        except (KeyError, AttributeError, TypeError) as e:
            raise ConfigError(f"checkpoint has no decoder weights ({e})") from None
        self.c_mean, self.c_std = np.asarray(n["c_mean"]), np.asarray(n["c_std"])
        self.u_mean, self.u_std = np.asarray(n["u_mean"]), np.asarray(n["u_std"])
        # The latent enters at zero: only the condition's columns of the first layer matter.
        self._W0c = self.W[0][:, self.latent :] / self.c_std
        self._b0 = self.b[0] - self._W0c @ self.c_mean
        # Fold the output scaling into the last layer as well.
        self._W2 = self.W[2] * self.u_std[:, None]
        self._b2 = self.b[2] * self.u_std + self.u_mean

    @property
    def n_u(self) -> int:
        """Length of the proposed sequence."""
        return int(self._W2.shape[0])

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


@functools.lru_cache(maxsize=8)
def _decoder(path: str, mtime: float) -> NumpyDecoder:
    return NumpyDecoder(read_checkpoint(Path(path)))


def load_decoder(path: str | Path) -> NumpyDecoder:
    """The numpy decoder of checkpoint ``path`` (cached while the file is unchanged)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(
            f"VAE checkpoint {str(path)!r} does not exist; train one with "
            "`vaisdc-mj make-dataset` and `vaisdc-mj train-vae`"
        )
    return _decoder(str(p.resolve()), p.stat().st_mtime)
