"""The algorithms: each module has a `Config`, `train(rng, config)` and `evaluate`."""
