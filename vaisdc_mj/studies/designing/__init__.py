"""Building design models from a plant (the floor under runs/).

Linearise, identify, robust model sets, stability over force, noise, PID tuning and the
clairvoyant bound. Imports nothing from the floors above: runs/, vae/, analyses/, report.
"""
