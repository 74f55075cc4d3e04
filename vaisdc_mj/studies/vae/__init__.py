"""VAE-MPC: a conditional VAE trained offline on MPC data (the paper's sections 3.4-3.6)."""
