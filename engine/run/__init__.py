"""Running the model: the packing, the impact, one realisation and its stop rule, the sound
speed, the golden self-check, sweeps (local or on Dask) and screens."""
