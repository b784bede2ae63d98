"""Layer 1: what every algorithm is built from: rollouts, returns, networks, policy heads,
replay, the training loop and its divergence guard, evaluation, statistics and Config fields."""
