"""Layer 3: running training programs: the engine (seeds x configs, compiled once, sharded over
devices), sweeps, checkpoints, the compilation cache and device set-up."""
