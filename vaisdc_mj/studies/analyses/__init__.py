"""The studies: the sim-to-model gap and its closure, transfer, envelopes, sensing, claims.

On designing/, runs/ and vae/; only the report (studies/report.py) is above it.
"""
