"""The studies layer: experiments built on the simulation and media layers.

Compare, gap and its closure, sweeps, envelopes, suite evaluation, linearisation,
identification, the claims audit, the report and the VAE.
"""
