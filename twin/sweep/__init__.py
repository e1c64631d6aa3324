"""Monte Carlo robustness sweeps and constrained gain tuning over batches of rigs."""
