"""Benchmarks (``vaisdc-mj bench ...``), written as JSON: speed targets live here."""
