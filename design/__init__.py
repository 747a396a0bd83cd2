"""design/: robot model, Lagrangian derivation, decentralized split, gains."""
