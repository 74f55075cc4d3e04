"""vaisdc-mj: a MuJoCo physics-validation testbed for the VAI-SDC controller.

The package is four layers and two drivers, each a folder; a layer imports only the
layers below it (tests/house/test_architecture.py):

- ``model``: the paper's model and design models as data, errors, configs, provenance
  (no import side effects; the only part ``controllers`` may import);
- ``sim``: scenarios, plants (paper, MuJoCo chain), the closed loop, batches, the
  dm_control suite, metrics, statistics;
- ``media``: figures and videos;
- ``studies``: experiments built on them (compare, gap, sweeps, envelopes, evaluation,
  linearisation, identification, claims, the report, the VAE);
- ``bench`` and ``cli`` on top.

Importing this package does nothing else: the GL backend is chosen when ``sim``
(the first layer that imports MuJoCo) is imported.
"""

__version__ = "0.1.0"
