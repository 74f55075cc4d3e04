"""The main job's VAE settings: the defaults of ``make-dataset`` and ``train-vae`` too.

Plain values (no import of torch or the dataset code), so that the command line shows
them in its help without loading either.
"""

__all__ = ["REPORT_DATASET", "REPORT_VAE"]

#: The main job's dataset. Ten times the data of the first version: with 40 episodes the
#: validation R^2 of even a deterministic regressor stayed below 0.9 (docs/findings.md,
#: "A fair VAE").
REPORT_DATASET = {"episodes": 400, "duration": 4.0, "seed": 0}
#: beta = 1: with the paper-like 1e-3 the latent carries the sequence, and the decoder at
#: the prior mean explains little of its variance. Batches of 2048 at lr 1e-2 with early
#: stopping on the validation loss (the best epoch kept), patience 40 (CHANGELOG.md).
REPORT_VAE = {"beta": 1.0, "epochs": 200, "batch": 2048, "lr": 1e-2, "patience": 40}
