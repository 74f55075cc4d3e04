"""A fair VAE: the diagnosis of the weak decoder, kept as a test that can fail."""

import numpy as np
import pytest

from vaisdc_mj.controllers.decoder import NumpyDecoder
from vaisdc_mj.studies.vae.dataset import DatasetConfig, load_dataset, make_dataset
from vaisdc_mj.studies.vae.model import VAEConfig, train_vae


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("vae")
    return load_dataset(make_dataset(DatasetConfig(episodes=40, duration=2.0, seed=1), out))


def _r2(ckpt, data) -> float:
    v = data.is_val
    P, T = NumpyDecoder(ckpt).batch(data.condition[v]), data.sequence[v]
    return 1.0 - float(np.sum((P - T) ** 2)) / float(np.sum((T - T.mean(0)) ** 2))


def test_the_latent_no_longer_carries_the_sequence(small):
    """With beta 1e-3 the latent encodes U and the decoder at the prior mean is poor."""
    weak = _r2(train_vae(small, VAEConfig(beta=1e-3, epochs=60)), small)
    fair = _r2(train_vae(small, VAEConfig(beta=1.0, epochs=60)), small)
    mlp = _r2(train_vae(small, VAEConfig(epochs=60, model="mlp")), small)
    assert weak < 0.8 <= fair
    assert mlp >= 0.8
