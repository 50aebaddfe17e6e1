"""Control agents for the AtmoTether environment (reference LQR and learned policies)."""
