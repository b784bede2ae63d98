"""Layer 4: tools on top of runs: figures, rendered frames, provenance records and the lecture's
experiment (`rljax reproduce`)."""
