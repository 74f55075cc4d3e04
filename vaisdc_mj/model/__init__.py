"""The model layer: the paper's model, design models as data, errors, configs, provenance.

No import side effects and no MuJoCo: `controllers` depends on this layer alone.
"""
